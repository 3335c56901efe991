"""The layers and floors, read from the source (docs/design.md §1): app -> views -> explain -> atloc, nothing upward,
and inside ``atloc`` the floors of ``FLOORS`` (the bottom modules, data, models, runs, evaluate, train, demo, the
command line), nothing upward either.

The import graph sees every way a module is imported, at any depth of the code (inside functions too):
``import x``, ``from x import y`` (relative ones resolved), and the calls that import by name:
``importlib.import_module`` / ``__import__`` / ``importlib.util.find_spec`` / ``pkgutil.resolve_name`` /
``runpy.run_module`` / ``importlib.resources.files``, however they are reached (``import importlib as il``,
``from importlib import import_module as im``, ``builtins.__import__``, the ``name=`` keyword, a relative name
with ``package=__package__``), the string code of ``exec`` / ``eval`` / ``compile``, and a command line that
runs a module (``[sys.executable, "-m", "explain.saliency"]``). A call whose module
name is not a string literal (an f-string, a concatenation, a variable, a table lookup), one that runs a file
(``runpy.run_path``, ``spec_from_file_location``, the file loaders), and an importer handed on instead of called
(``f = importlib.import_module``, ``getattr(importlib, ...)``, ``map(import_module, ...)``) is a *dynamic
site*: it fails unless ``DYNAMIC_IMPORTS`` lists it, keyed by (module, function, the argument as written),
with every module it can reach, the code's own table those come from (checked equal), a reason and its
measured cost (``scripts/import_costs.py``). The reached modules are edges of the graph like any other, so
they are held to the layers and the floors too. ``python -m tests.test_layers`` prints every dynamic site with
what its table gives now.

``atloc.cli`` is the ``atloc`` command's dispatcher, on top of everything: the only place under ``atloc``
that may import explain, views or app, and nothing but itself (and ``python -m atloc``) imports it.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import pytest

from tests.helpers import fake_package_tree

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("atloc", "explain", "views", "app")
#: What each layer may import of the project (besides itself and, for the dispatcher, everything).
ALLOWED = {"atloc": {"atloc"}, "explain": {"atloc", "explain"}, "views": {"atloc", "explain", "views"},
           "app": {"atloc", "explain", "views", "app"}}
DISPATCHER = "atloc.cli"
#: The dispatcher and ``python -m atloc``, which only calls it.
TOP = (DISPATCHER, "atloc.__main__")

# ----------------------------------------------------------------------------------------------- the floors of atloc

#: ``atloc``'s floors, bottom first: a module of ``atloc`` imports modules of its own floor and of those below,
#: never of one above. A name stands for the module and everything under it (the package ``atloc`` itself for
#: its ``__init__`` alone); the longest name that matches a module places it. Read off the graph
#: (``import_graph()``) and docs/design.md §1: ``atloc.command`` and what it needs at the very bottom,
#: ``atloc.runs`` below both training and evaluation, the dispatcher on top.
FLOORS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("bottom: what every entry point needs, the standard library, numpy or torch alone",
     ("atloc", "atloc.errors", "atloc.fileio", "atloc.geometry", "atloc.command", "atloc.ports", "atloc.cpu",
      "atloc.memory", "atloc.servers", "atloc.side_executor", "atloc.demo.defaults")),
    # standard_tables: every DatasetFormat holds its StandardTables (the readers import it), and it asks the
    # registry for the format names
    ("data: datasets, their formats and readers, the generated scenes", ("atloc.data", "atloc.standard_tables")),
    # precision times a ResNet34 (atloc.models.resnet) to choose bf16 or fp32
    ("models: the networks and what runs them", ("atloc.models", "atloc.losses", "atloc.precision")),
    ("runs: the run folder, its config and checkpoint, opening it, importing one", ("atloc.runs",)),
    ("evaluate: scoring a run and what reports on it",
     ("atloc.evaluate", "atloc.pose_metrics", "atloc.ground_truths", "atloc.plots", "atloc.environment")),
    ("train: training runs (validating with atloc.evaluate)", ("atloc.train",)),
    ("demo: the demo's recipe, plan and run (training and evaluating)", ("atloc.demo",)),
    ("command line: the dispatcher", ("atloc.cli", "atloc.__main__")),
)

# --------------------------------------------------------------------------------------------------- the scanner

#: Calls that import the module their argument names: qualified name -> (keyword names, position) of it.
NAME_IMPORTERS: dict[str, tuple[tuple[str, ...], int]] = {
    "importlib.import_module": (("name",), 0),
    "importlib.__import__": (("name",), 0),
    "builtins.__import__": (("name",), 0),
    "importlib.util.find_spec": (("name",), 0),
    "pkgutil.resolve_name": (("name",), 0),
    "runpy.run_module": (("mod_name",), 0),
    "importlib.resources.files": (("anchor", "package"), 0),
}
#: Calls that run the code of a file as a module: never resolved here, always a dynamic site.
PATH_IMPORTERS = frozenset({"runpy.run_path", "importlib.util.spec_from_file_location",
                            "importlib.machinery.SourceFileLoader", "importlib.machinery.SourcelessFileLoader",
                            "importlib.machinery.ExtensionFileLoader", "zipimport.zipimporter"})
#: Calls that compile a string: a literal is scanned as code, anything else is a dynamic site.
CODE_RUNNERS = frozenset({"builtins.exec", "builtins.eval", "builtins.compile"})
#: The modules those live in: handing one of them on (``getattr(importlib, name)``) is a dynamic site too.
IMPORT_MACHINERY = frozenset({"importlib", "importlib.util", "importlib.machinery", "importlib.resources",
                              "runpy", "pkgutil", "builtins", "zipimport"})
#: The names an import call is known by where its origin is not (``self.loader.import_module(...)``).
BY_LAST_NAME = {"import_module": "importlib.import_module", "__import__": "builtins.__import__",
                "find_spec": "importlib.util.find_spec", "resolve_name": "pkgutil.resolve_name",
                "run_module": "runpy.run_module", "run_path": "runpy.run_path",
                "spec_from_file_location": "importlib.util.spec_from_file_location"}
_BUILTIN_NAMES = {"__import__", "exec", "eval", "compile", "getattr"}


@dataclass(frozen=True)
class Site:
    """One import in the code: where (module, the qualified name of the enclosing function or "" at module level,
    line), what (the module it imports, or None for a dynamic site) and how it is written (``argument``: the
    module name for an import statement, the argument's source for a call, ``<reference to X>`` for an importer
    handed on)."""

    module: str
    function: str
    line: int
    target: str | None
    argument: str
    how: str
    in_function: bool = False
    typing_only: bool = False  # under ``if TYPE_CHECKING:``

    @property
    def key(self) -> tuple[str, str, str]:
        return self.module, self.function, self.argument


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def project_files(root: Path = ROOT) -> dict[str, Path]:
    """module name -> source file, for every module of the four packages under ``root``."""
    return {module_name(p, root): p for package in PACKAGES for p in sorted((root / package).rglob("*.py"))}


def _string(node: ast.expr | None) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


class _Scanner(ast.NodeVisitor):
    def __init__(self, module: str, is_package: bool, known: set[str]):
        self.module, self.known = module, known
        self.package = module if is_package else module.rpartition(".")[0]
        self.sites: list[Site] = []
        self.bindings: dict[str, str] = {}  # a name bound by an import -> what it names
        self.scope: list[str] = []
        self.functions = 0  # how many of the enclosing scopes are functions
        self.typing_only = 0
        self.called: set[int] = set()  # nodes in a call's function position
        self.bases: set[int] = set()  # nodes that are the value of an attribute access

    # -- what a name refers to
    def bind(self, tree: ast.AST) -> None:
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    self.bindings[a.asname or a.name.partition(".")[0]] = a.name if a.asname else \
                        a.name.partition(".")[0]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                for a in node.names:
                    self.bindings[a.asname or a.name] = f"{node.module}.{a.name}"

    def qualify(self, node: ast.expr) -> str | None:
        if isinstance(node, ast.Name):
            if node.id in self.bindings:
                return self.bindings[node.id]
            if node.id == "__builtins__":
                return "builtins"
            return f"builtins.{node.id}" if node.id in _BUILTIN_NAMES else None
        if isinstance(node, ast.Attribute):
            base = self.qualify(node.value)
            return f"{base}.{node.attr}" if base else None
        return None

    def callee(self, func: ast.expr) -> str | None:
        name = self.qualify(func)
        if name in NAME_IMPORTERS or name in PATH_IMPORTERS or name in CODE_RUNNERS or name == "builtins.getattr":
            return name
        last = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
        if name is None and last in BY_LAST_NAME:
            return BY_LAST_NAME[last]
        return name

    # -- recording
    def add(self, node: ast.AST, target: str | None, argument: str, how: str) -> None:
        self.sites.append(Site(self.module, ".".join(self.scope), getattr(node, "lineno", 0), target, argument, how,
                               self.functions > 0, self.typing_only > 0))

    def resolve_relative(self, name: str, level: int, package: str | None = None) -> str | None:
        base = (self.package if package is None else package).split(".")
        if level > len(base) or not base[0]:  # beyond the top package (an ImportError when run)
            return None
        base = base[:len(base) - level + 1]
        return ".".join(base + ([name] if name else []))

    # -- the visitor
    def _scoped(self, node, name: str, function: bool) -> None:
        self.scope.append(name)
        self.functions += function
        self.generic_visit(node)
        self.functions -= function
        self.scope.pop()

    def visit_FunctionDef(self, node):
        for d in node.decorator_list:
            self.visit(d)
        self.visit(node.args)
        self.scope.append(node.name)
        self.functions += 1
        for stmt in node.body:
            self.visit(stmt)
        self.functions -= 1
        self.scope.pop()

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_If(self, node):
        typing = isinstance(node.test, (ast.Name, ast.Attribute)) and \
            (self.qualify(node.test) == "typing.TYPE_CHECKING" or getattr(node.test, "id", None) == "TYPE_CHECKING")
        self.visit(node.test)
        self.typing_only += typing
        for stmt in node.body:
            self.visit(stmt)
        self.typing_only -= typing
        for stmt in node.orelse:
            self.visit(stmt)

    def visit_Lambda(self, node):
        self._scoped(node, "<lambda>", True)

    def visit_ClassDef(self, node):
        self._scoped(node, node.name, False)

    def visit_Import(self, node):
        for a in node.names:
            self.add(node, a.name, a.name, "import")

    def visit_ImportFrom(self, node):
        if node.module == "__future__":
            return
        base = self.resolve_relative(node.module or "", node.level) if node.level else node.module
        if base is None:
            return
        self.add(node, base, base, "from")
        for a in node.names:
            if f"{base}.{a.name}" in self.known:  # `from explain import saliency`
                self.add(node, f"{base}.{a.name}", f"{base}.{a.name}", "from")

    def visit_Attribute(self, node):
        self.bases.add(id(node.value))
        self._reference(node)
        self.generic_visit(node)

    def visit_Name(self, node):
        self._reference(node)

    def _reference(self, node) -> None:
        if id(node) in self.called:
            return
        name = self.qualify(node)
        if isinstance(node, ast.Name) and node.id == "__builtins__":
            name = "builtins"
        if name in NAME_IMPORTERS or name in PATH_IMPORTERS or name in CODE_RUNNERS or \
                (name in IMPORT_MACHINERY and id(node) not in self.bases) or \
                (name and name.endswith(".__dict__") and name.rpartition(".")[0] in IMPORT_MACHINERY):
            self.add(node, None, f"<reference to {name}>", "reference")

    def visit_List(self, node):
        for flag, value in zip(node.elts, node.elts[1:]):  # [sys.executable, "-m", "explain.saliency", ...]
            if _string(flag) == "-m":
                self.add(node, _string(value), _string(value) or ast.unparse(value), "python -m")
        self.generic_visit(node)

    visit_Tuple = visit_List

    def visit_Call(self, node):
        self.called.add(id(node.func))
        name = self.callee(node.func)
        if name in NAME_IMPORTERS:
            self._name_import(node, name)
        elif name in PATH_IMPORTERS:
            self.add(node, None, ast.unparse(node), name)
        elif name in CODE_RUNNERS:
            self._code(node, name)
        elif name == "builtins.getattr" and len(node.args) >= 2:
            owner, attr = self.qualify(node.args[0]), _string(node.args[1])
            if (attr is not None and (f"{owner}.{attr}" in NAME_IMPORTERS or f"{owner}.{attr}" in PATH_IMPORTERS
                                      or attr in BY_LAST_NAME)) or (attr is None and owner in IMPORT_MACHINERY):
                self.add(node, None, f"<reference to {ast.unparse(node)}>", "reference")
                self.bases.add(id(node.args[0]))  # one site, not a second for the module handed to getattr
        self.generic_visit(node)

    def _argument(self, node: ast.Call, keywords: tuple[str, ...], position: int) -> ast.expr | None:
        for kw in node.keywords:
            if kw.arg in keywords:
                return kw.value
        if any(isinstance(a, ast.Starred) for a in node.args[:position + 1]):
            return None
        return node.args[position] if len(node.args) > position else None

    def _package_of(self, node: ast.expr | None) -> str | None:
        if isinstance(node, ast.Name) and node.id in ("__package__", "__name__"):
            return self.package if node.id == "__package__" else self.module
        return _string(node)

    def _name_import(self, node: ast.Call, how: str) -> None:
        keywords, position = NAME_IMPORTERS[how]
        arg = self._argument(node, keywords, position)
        name = _string(arg)
        written = ast.unparse(arg) if arg is not None else ast.unparse(node)
        if name is not None and how == "pkgutil.resolve_name":
            name = name.partition(":")[0]
        if name is not None and name.startswith("."):  # relative: needs the package it is relative to
            level = len(name) - len(name.lstrip("."))
            if how.endswith("__import__"):
                name = None
            else:
                package = self._package_of(self._argument(node, ("package",), 1))
                name = self.resolve_relative(name[level:], level, package) if package else None
        elif name is not None and how.endswith("__import__"):
            level_node = self._argument(node, ("level",), 4)
            level = level_node.value if isinstance(level_node, ast.Constant) else 0 if level_node is None else None
            if level:
                name = self.resolve_relative(name, level) if isinstance(level, int) else None
            elif level is None:
                name = None
            fromlist = self._argument(node, ("fromlist",), 3)
            if name is not None and fromlist is not None:
                try:
                    items = ast.literal_eval(fromlist)
                except ValueError:
                    name = None
                else:
                    for item in items or ():
                        if f"{name}.{item}" in self.known:
                            self.add(node, f"{name}.{item}", f"{name}.{item}", how)
        self.add(node, name, name if name is not None else written, how)

    def _code(self, node: ast.Call, how: str) -> None:
        code = _string(self._argument(node, ("source",), 0))
        if code is None:
            self.add(node, None, ast.unparse(node), how)
            return
        try:
            tree = ast.parse(code, mode="exec")
        except SyntaxError:
            tree = ast.parse(code, mode="eval")
        self.bind(tree)
        for child in ast.iter_child_nodes(tree):
            self.visit(child)


def import_sites(source: str, module: str, is_package: bool = False, known: Iterable[str] = ()) -> list[Site]:
    """Every import of ``source`` (the module ``module``; ``known``: the project's module names, to tell a
    submodule from a name in ``from package import name``), at any depth of the code."""
    tree = ast.parse(source)
    scanner = _Scanner(module, is_package, set(known))
    scanner.bind(tree)
    scanner.visit(tree)
    return scanner.sites


def imports_of(source: str, module: str, is_package: bool = False, known: Iterable[str] = ()) -> set[str]:
    """Every module name ``source`` (the module ``module``) imports by name (dynamic sites left out)."""
    return {s.target for s in import_sites(source, module, is_package, known) if s.target}


def all_sites(root: Path = ROOT) -> dict[str, list[Site]]:
    """module -> its import sites, for every module of the four packages under ``root``."""
    files = project_files(root)
    return {name: import_sites(path.read_text(encoding="utf-8"), name, path.name == "__init__.py", files)
            for name, path in files.items()}


# --------------------------------------------------------------------------------------------- the dynamic sites


@dataclass(frozen=True)
class Dynamic:
    """A listed dynamic site: ``reaches``, every module it can import, written out; ``table``, the same as the
    code's own table gives it (read from the source, or by importing the light module that holds it); why it is
    dynamic and what importing its targets up front would cost (``scripts/import_costs.py``)."""

    reaches: tuple[str, ...]
    table: Callable[[], Iterable[str]]
    reason: str
    cost: str


def constant(path: str, name: str, root: Path = ROOT):
    """The value of the module-level constant ``name`` of ``path`` (relative to ``root``), read from the source."""
    for node in ast.parse((root / path).read_text(encoding="utf-8")).body:
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) \
            else []
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return ast.literal_eval(node.value)
    raise LookupError(f"{path}: no constant {name}")


def _dispatcher_targets() -> set[str]:
    from atloc.cli import leaves

    return {target.partition(":")[0] for target in leaves().values()}


def _importer_modules() -> set[str]:
    from atloc.runs.importers import IMPORTERS

    return {target.partition(":")[0] for target in IMPORTERS.values()}


def _cache_key_modules() -> set[str]:
    from explain.cache_key import COMPUTED_BY

    return {m for modules in COMPUTED_BY.values() for m in modules}


_COMMAND_MODULES = ("atloc.cli.app", "atloc.cli.data", "atloc.cli.demo", "atloc.cli.eval", "atloc.cli.info",
                    "atloc.cli.release_import", "atloc.cli.synth", "atloc.cli.train", "explain.attention",
                    "explain.cache", "explain.demo", "explain.distractors", "explain.embeddings",
                    "explain.faithfulness", "explain.feature_distance", "explain.neighbours", "explain.retrieval",
                    "explain.robustness", "explain.saliency", "explain.sanity", "views.rerun_view",
                    "views.viser_view")
_CACHE_KEY_MODULES = (
    "atloc.data", "atloc.geometry", "atloc.models", "atloc.pose_metrics", "atloc.runs.checkpoint", "atloc.runs.data",
    "atloc.runs.open", "atloc.runs.run_dir", "explain.attention", "explain.cache", "explain.cache_key",
    "explain.controls", "explain.embedding_maps", "explain.embedding_metrics", "explain.gradcam_layer", "explain.knn",
    "explain.map_normalisation", "explain.method_options", "explain.randomise", "explain.saliency",
    "explain.saliency_methods", "explain.saliency_targets", "explain.split_features")

#: The dynamic import sites: (module, function, the module-name argument as written) -> what it reaches and why.
#: Costs: scripts/import_costs.py (NAME@AFTER: NAME's import after AFTER's) on an Intel Xeon with 2 logical CPUs
#: shared with other jobs (load average 1 to 5), best of 3.
DYNAMIC_IMPORTS: dict[tuple[str, str, str], Dynamic] = {
    ("atloc.cli", "load_command", "module"): Dynamic(
        _COMMAND_MODULES, _dispatcher_targets,
        "the dispatcher: a command's module is imported when that command runs, from the table COMMANDS",
        "importing the 22 command modules up front: 8.6 s here (best of 3 at load average 5; torch, torchvision, "
        "captum, sklearn, matplotlib, cv2), against 61 ms for `atloc --help`'s parser as it is"),
    ("atloc.cli", "summary", "target.split(':')[0]"): Dynamic(
        _COMMAND_MODULES, _dispatcher_targets,
        "the dispatcher's help lines: find_spec locates a command's module to read its docstring, not to run it",
        "none: find_spec imports the parent packages only (docstrings, light)"),
    ("atloc.data.formats", "dataset_format", "module"): Dynamic(
        ("atloc.data.cambridge", "atloc.data.robotcar", "atloc.data.sevenscenes"),
        lambda: constant("atloc/data/formats.py", "FORMAT_MODULES").values(),
        "the registry: each reader defines its FORMAT with this module's DatasetFormat (a reader imports this "
        "module, so this one cannot import the readers at its top), and a reader is imported when its format is "
        "asked for",
        "the three readers after atloc.data.formats: 142 ms (sevenscenes: cv2, numpy), 141 ms (robotcar), 80 ms "
        "(cambridge), for every user of FORMAT_NAMES (atloc.data.index, atloc.runs.config)"),
    ("atloc.runs", "__getattr__", "f'atloc.runs.{_EXPORTS[name]}'"): Dynamic(
        ("atloc.runs.config", "atloc.runs.open", "atloc.runs.run_dir"),
        lambda: {f"atloc.runs.{m}" for m in constant("atloc/runs/__init__.py", "_EXPORTS").values()},
        "`from atloc.runs import open_run` is imported on first use, so atloc.runs.config (which command "
        "parsers read) does not bring torch in through atloc.runs.open",
        "atloc.runs.open after atloc.runs.config: 1306 ms (torch, cv2)"),
    ("atloc.runs.importers", "importer", "module"): Dynamic(
        ("atloc.runs.geomapnet_import", "atloc.runs.ms_transformer_import", "atloc.runs.release_import"),
        _importer_modules,
        "`atloc import --model` names its importer as 'module:function' (IMPORTERS, SOURCES); the command's "
        "parser reads the keys; one family's importer is imported when it runs",
        "the importers after atloc.runs.importers: 120 ms (release_import), 124 ms (geomapnet_import), "
        "104 ms (ms_transformer_import), numpy, on `atloc import --help` and every bad flag; 1.3 s more (torch) "
        "once they import atloc.models at their tops"),
    ("atloc.models.uninitialised", "_init_bindings", "module_name"): Dynamic(
        ("torch.nn.modules.activation",), lambda: constant("atloc/models/uninitialised.py", "BOUND_BY_NAME"),
        "torch's modules that bind nn.init functions by name, patched by without_weight_init",
        "none: torch is imported already"),
    ("explain.cache_key", "source_files", "name"): Dynamic(
        _CACHE_KEY_MODULES, _cache_key_modules,
        "a cache key hashes the source files of the modules that compute it (COMPUTED_BY): find_spec locates "
        "them, it does not run them",
        "none: find_spec imports the parent packages only"),
}


def _pattern(argument: str) -> re.Pattern | None:
    """The module names an f-string argument can produce, as a regular expression (None: not an f-string)."""
    try:
        node = ast.parse(argument, mode="eval").body
    except SyntaxError:
        return None
    if not isinstance(node, ast.JoinedStr):
        return None
    return re.compile("".join(re.escape(v.value) if isinstance(v, ast.Constant) else r"[\w.]+" for v in node.values))


def dynamic_problems(sites: dict[str, list[Site]], listed: dict[tuple[str, str, str], Dynamic]) -> list[str]:
    """What is wrong between the dynamic sites of the code and their listing: a site not listed, a listing with
    no site, listed targets that are not the table's, a target its f-string cannot produce."""
    found = {s.key: s for module in sites.values() for s in module if s.target is None}
    problems = [f"{s.module}:{s.line} ({s.function or 'module level'}): {s.how} of {s.argument}, a module not "
                f"written out: list {key} in DYNAMIC_IMPORTS with every module it reaches, or import by name"
                for key, s in sorted(found.items()) if key not in listed]
    problems += [f"DYNAMIC_IMPORTS lists {key}, which is no longer in the code" for key in sorted(listed)
                 if key not in found]
    for key, entry in sorted(listed.items()):
        if key not in found:
            continue
        table = set(entry.table())
        if set(entry.reaches) != table:
            problems.append(f"{key}: listed {sorted(entry.reaches)}, the code's table gives {sorted(table)}")
        pattern = _pattern(key[2])
        problems += [f"{key}: {m} is not what {key[2]} can produce" for m in sorted(entry.reaches)
                     if pattern and not pattern.fullmatch(m)]
        if not entry.reason.strip() or not entry.cost.strip():
            problems.append(f"{key}: give the reason and the measured cost")
    return problems


def import_graph(root: Path = ROOT, listed: dict[tuple[str, str, str], Dynamic] | None = None
                 ) -> dict[str, set[str]]:
    """module -> the project modules it imports, for every module of the four packages under ``root``: every
    import by name, and what the listed dynamic sites (``DYNAMIC_IMPORTS`` for the real tree) reach."""
    listed = DYNAMIC_IMPORTS if listed is None and root == ROOT else listed or {}
    graph = {}
    for module, sites in all_sites(root).items():
        targets = {s.target for s in sites if s.target} | {
            m for s in sites if s.target is None and s.key in listed for m in listed[s.key].reaches}
        graph[module] = {m for m in targets if m.split(".")[0] in PACKAGES and m != module}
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


def floor_of(module: str, floors=FLOORS) -> int | None:
    """The index in ``floors`` of the floor ``module`` (of ``atloc``) is on, or None."""
    best: tuple[int, int] | None = None
    for rank, (_, names) in enumerate(floors):
        for name in names:
            if module == name or ("." in name and module.startswith(name + ".")):
                if best is None or len(name) > best[0]:
                    best = (len(name), rank)
    return None if best is None else best[1]


def floor_violations(graph: dict[str, set[str]], floors=FLOORS) -> list[tuple[str, str, str]]:
    """(importer, imported, "floor -> higher floor") for every import inside ``atloc`` that points up a floor."""
    bad = []
    for module, imported in sorted(graph.items()):
        if module.split(".")[0] != "atloc":
            continue
        own = floor_of(module, floors)
        for target in sorted(imported):
            theirs = floor_of(target, floors) if target.split(".")[0] == "atloc" else None
            if own is not None and theirs is not None and theirs > own:
                bad.append((module, target, f"{floors[own][0].split(':')[0]} -> {floors[theirs][0].split(':')[0]}"))
    return bad


# ------------------------------------------------------------------------------------------------------ the tests


def test_no_import_runs_upward():
    bad = upward_imports(import_graph())
    assert not bad, "imports against the layers (docs/design.md §1):\n" + "\n".join(f"  {a} -> {b}" for a, b in bad)


def test_every_dynamic_import_is_listed_with_what_it_reaches():
    problems = dynamic_problems(all_sites(), DYNAMIC_IMPORTS)
    assert not problems, "\n".join(problems)


def test_every_atloc_module_is_on_a_floor():
    missing = sorted(m for m in project_files() if m.split(".")[0] == "atloc" and floor_of(m) is None)
    assert not missing, f"put these in tests/test_layers.py FLOORS: {missing}"


def test_no_atloc_module_imports_a_higher_floor():
    bad = floor_violations(import_graph())
    assert not bad, "imports up atloc's floors (tests/test_layers.py FLOORS):\n" + "\n".join(
        f"  {a} -> {b}  ({how})" for a, b, how in bad)


def test_the_command_layer_imports_only_the_bottom():
    graph = import_graph()
    assert all(any(_is(m, ok) for ok in ("atloc.errors", "atloc.demo.defaults")) for m in graph["atloc.command"]), \
        graph["atloc.command"]
    for user in ("explain.cache", "explain.saliency", "views.rerun_view", "views.viser_view", "atloc.cli"):
        assert any(_is(m, "atloc.command") for m in graph[user]), user


def test_the_checker_sees_lazy_imports_and_import_module(tmp_path):
    """The graph must catch what a plain top-of-file scan misses (else the test above proves nothing)."""
    root = fake_package_tree(tmp_path, PACKAGES, {
        "views/trajectory.py": "",
        "explain/a.py": "def f():\n    from views import trajectory\n",
        "atloc/b.py": "import importlib\nimportlib.import_module('app.d')\n",
        "views/c.py": "from atloc.cli import main\n",
        "atloc/cli.py": "import explain.a\n",  # the dispatcher may
        "app/d.py": "from . import e\nfrom ..explain import a\n",
        "atloc/runs/__init__.py": "from . import open\n",  # relative, in a package's __init__: atloc.runs.open
        "atloc/runs/open.py": "",
    })
    bad = upward_imports(import_graph(root))
    assert bad == [("atloc.b", "app.d"), ("explain.a", "views"), ("explain.a", "views.trajectory"),
                   ("views.c", "atloc.cli")], bad
    assert "atloc.runs.open" in import_graph(root)["atloc.runs"]


def test_the_checker_sees_import_module_however_it_is_reached(tmp_path):
    """Aliases of importlib and of import_module, the ``name=`` keyword, ``__import__`` (builtin, keyword, fromlist,
    relative level), find_spec, resolve_name, runpy.run_module, importlib.resources, relative names with
    ``package=__package__``, the string code of ``exec``: each is an edge, each caught pointing upward."""
    root = fake_package_tree(tmp_path, PACKAGES, {
        "views/v1.py": "", "views/v2.py": "", "views/v3.py": "", "views/v4.py": "", "views/v5.py": "",
        "views/v6.py": "", "views/v7.py": "", "views/v8.py": "", "views/v9.py": "", "views/v10.py": "",
        "views/v11.py": "", "views/v12.py": "", "views/v13.py": "", "views/v14.py": "",
        "explain/x.py": "",
        "explain/a.py": (
            "import importlib as il\n"
            "from importlib import import_module as im\n"
            "import importlib.util\n"
            "from importlib import util as u\n"
            "import builtins, pkgutil, runpy\n"
            "from importlib.resources import files\n"
            "def f():\n"
            "    il.import_module('views.v1')\n"
            "    im(name='views.v2')\n"
            "    __import__('views.v3')\n"
            "    builtins.__import__(name='views.v4')\n"
            "    importlib.util.find_spec('views.v5')\n"
            "    u.find_spec(name='views.v6')\n"
            "    pkgutil.resolve_name('views.v7:main')\n"
            "    runpy.run_module(mod_name='views.v8')\n"
            "    files('views.v9')\n"
            "    exec('import views.v10')\n"
            "    __import__('views', fromlist=['v11'])\n"
            "    il.import_module('.x', package=__package__)\n"  # explain.x: allowed
            "    self.loader.import_module('views.v12')\n"  # an importer of unknown origin, by its name
            "    eval(\"__import__('views.v13')\")\n"
            "    subprocess.run([sys.executable, '-m', 'views.v14'])\n"),
    })
    graph = import_graph(root)
    assert "explain.x" in graph["explain.a"]
    assert upward_imports(graph) == sorted(("explain.a", t) for t in (
        "views", "views.v1", "views.v2", "views.v3", "views.v4", "views.v5", "views.v6", "views.v7", "views.v8",
        "views.v9", "views.v10", "views.v11", "views.v12", "views.v13", "views.v14")), upward_imports(graph)
    assert dynamic_problems(all_sites(root), {}) == []


def test_a_dynamic_import_fails_unless_listed(tmp_path):
    """An f-string, a concatenation, a variable, a table lookup, ``runpy.run_path``, a loader of a file, an
    importer handed on (assigned, passed, fetched with getattr or ``__dict__``), code not written out and
    ``python -m`` of a name: each a site to list."""
    root = fake_package_tree(tmp_path, PACKAGES, {"atloc/a.py": (
        "import importlib, runpy\n"
        "import importlib.util as iu\n"
        "from importlib import import_module\n"
        "TABLE = {'x': 'app.main'}\n"
        "def f(name, code):\n"
        "    importlib.import_module(f'app.{name}')\n"
        "    importlib.import_module('app.' + name)\n"
        "    import_module(name)\n"
        "    importlib.import_module(TABLE[name])\n"
        "    importlib.import_module(*name)\n"
        "    runpy.run_path('app/main.py')\n"
        "    iu.spec_from_file_location('m', name)\n"
        "    load = importlib.import_module\n"
        "    list(map(import_module, name))\n"
        "    getattr(importlib, 'import_module')('app.main')\n"
        "    getattr(importlib, name)\n"
        "    exec(code)\n"
        "    __builtins__.__import__\n"
        "    importlib.__dict__['import_module']\n"
        "    find_spec(name)\n"  # unbound: known by its name
        "    subprocess.run([sys.executable, '-m', name])\n")})
    sites = all_sites(root)
    written = [s.argument for s in sites["atloc.a"] if s.target is None]
    assert written == [
        "f'app.{name}'", "'app.' + name", "name", "TABLE[name]", "importlib.import_module(*name)",
        "runpy.run_path('app/main.py')", "iu.spec_from_file_location('m', name)",
        "<reference to importlib.import_module>", "<reference to importlib.import_module>",
        "<reference to getattr(importlib, 'import_module')>", "<reference to getattr(importlib, name)>",
        "exec(code)", "<reference to builtins.__import__>", "<reference to importlib.__dict__>", "name",
        "name"], written
    assert len(dynamic_problems(sites, {})) == len(set(written))  # one listing covers a function's same argument
    assert upward_imports(import_graph(root)) == []  # nothing it can see: hence the listing


def test_a_listed_dynamic_site_is_checked_against_its_table(tmp_path):
    """A listing must match the code's table, name sites that exist, stay within its f-string's pattern, and
    what it reaches is held to the layers."""
    root = fake_package_tree(tmp_path, PACKAGES, {
        "atloc/a.py": "import importlib\nNAMES = ('b', 'c')\ndef f(n):\n    importlib.import_module(f'atloc.{n}')\n",
        "atloc/b.py": "", "atloc/c.py": "",
        "explain/d.py": "import importlib\nMODULES = {'v': 'views.w'}\n"
                        "def g(k):\n    return importlib.import_module(MODULES[k])\n",
        "views/w.py": ""})
    names = lambda: [f"atloc.{n}" for n in constant("atloc/a.py", "NAMES", root)]  # noqa: E731
    modules = lambda: constant("explain/d.py", "MODULES", root).values()  # noqa: E731
    good = {("atloc.a", "f", "f'atloc.{n}'"): Dynamic(("atloc.b", "atloc.c"), names, "why", "1 ms"),
            ("explain.d", "g", "MODULES[k]"): Dynamic(("views.w",), modules, "why", "1 ms")}
    assert dynamic_problems(all_sites(root), good) == []
    assert upward_imports(import_graph(root, good)) == [("explain.d", "views.w")]  # the listed target, upward
    wrong = {**good, ("atloc.a", "f", "f'atloc.{n}'"): Dynamic(("atloc.b",), names, "why", "1 ms"),
             ("atloc.a", "h", "x"): Dynamic((), list, "why", "1 ms"),
             ("explain.d", "g", "MODULES[k]"): Dynamic(("views.w",), modules, "", "")}
    assert dynamic_problems(all_sites(root), wrong) == [
        "DYNAMIC_IMPORTS lists ('atloc.a', 'h', 'x'), which is no longer in the code",
        "('atloc.a', 'f', \"f'atloc.{n}'\"): listed ['atloc.b'], the code's table gives ['atloc.b', 'atloc.c']",
        "('explain.d', 'g', 'MODULES[k]'): give the reason and the measured cost"]
    outside = {**good, ("atloc.a", "f", "f'atloc.{n}'"): Dynamic(("app.x",), lambda: ["app.x"], "why", "1 ms")}
    assert dynamic_problems(all_sites(root), outside) == [
        "('atloc.a', 'f', \"f'atloc.{n}'\"): app.x is not what f'atloc.{n}' can produce"]


def test_the_floor_check_sees_an_import_up_the_floors(tmp_path):
    """A data module importing a run module (lazily, even), a model importing evaluation through importlib: caught;
    the other way round is fine; a module on no floor is reported."""
    root = fake_package_tree(tmp_path, PACKAGES, {
        "atloc/data/__init__.py": "", "atloc/data/index.py": "def f():\n    from atloc.runs import open\n",
        "atloc/data/scene.py": "from ..runs import open\n__import__('runs', globals(), None, ['open'], 2)\n",
        "atloc/runs/__init__.py": "", "atloc/runs/open.py": "from atloc.data import index\n",
        "atloc/models.py": "import importlib\nimportlib.import_module('atloc.evaluate')\n",
        "atloc/evaluate.py": "import atloc.models\n", "atloc/stray.py": ""})
    floors = (("bottom", ("atloc",)), ("data", ("atloc.data",)), ("models", ("atloc.models",)),
              ("runs", ("atloc.runs",)), ("evaluate", ("atloc.evaluate",)))
    assert floor_violations(import_graph(root), floors) == [
        ("atloc.data.index", "atloc.runs", "data -> runs"), ("atloc.data.index", "atloc.runs.open", "data -> runs"),
        ("atloc.data.scene", "atloc.runs", "data -> runs"), ("atloc.data.scene", "atloc.runs.open", "data -> runs"),
        ("atloc.models", "atloc.evaluate", "models -> evaluate")]
    assert floor_of("atloc.stray", floors) is None and floor_of("atloc", floors) == 0
    assert floor_of("atloc.demo.defaults") == 0 and floor_of("atloc.demo.run") == floor_of("atloc.demo")


def test_every_analysis_with_a_cli_is_an_atloc_explain_command():
    from atloc.cli import ANALYSES

    with_cli = sorted(p.stem for p in (ROOT / "explain").glob("*.py")
                      if any(isinstance(n, ast.Assign) and any(getattr(x, "id", None) == "COMMAND" for x in n.targets)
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


if __name__ == "__main__":
    # `python -m tests.test_layers`: each dynamic site, listed or not, with what the code's table gives now (the
    # `reaches` to write in DYNAMIC_IMPORTS), and what is wrong with the listing.
    found = {s.key: s for sites in all_sites().values() for s in sites if s.target is None}
    for key, site in sorted(found.items()):
        entry = DYNAMIC_IMPORTS.get(key)
        reaches = sorted(entry.table()) if entry else "NOT LISTED"
        print(f"{key!r}  # {site.how}, line {site.line}\n    reaches: {reaches}")
    print("\n".join(dynamic_problems(all_sites(), DYNAMIC_IMPORTS)) or "DYNAMIC_IMPORTS matches the code")
