"""The saliency methods as classes: one registry they are chosen from by name, what each says of itself, and no
comparison of a method's name anywhere else in the explain layer, the views or the app."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest
import torch
from torch import nn

import explain.saliency_methods as methods
from atloc.errors import AtLocError
from explain.method_options import MethodOptions
from explain.saliency_targets import DEFAULT_TARGET, RELEASE_TARGET

ROOT = Path(__file__).resolve().parents[2]


def test_the_registry_holds_every_method_once_under_its_own_name():
    assert methods.METHODS == ("gradxinput", "saliency", "integrated_gradients", "smoothgrad", "gradcam", "release")
    assert all(cls.name == name for name, cls in methods.SALIENCY_METHODS.items())
    assert methods.CHEAP_METHODS == ("gradxinput", "saliency", "gradcam", "release")
    assert methods.SIGNED_METHODS == ("gradxinput", "saliency", "integrated_gradients")
    chosen = methods.saliency_method("gradcam")
    assert isinstance(chosen, methods.GradCam) and methods.saliency_method(chosen) is chosen
    assert chosen == methods.saliency_method("gradcam") != methods.saliency_method("gradxinput")
    for cls in methods.SALIENCY_METHODS.values():  # each its own attribute(), captum's habit
        assert cls._attribute is not methods.SaliencyMethod._attribute, cls


def test_a_bad_name_is_a_one_line_error_naming_the_methods():
    with pytest.raises(AtLocError) as err:
        methods.saliency_method("lime")
    assert str(err.value) == ("method 'lime' does not exist; methods: gradxinput, saliency, integrated_gradients, "
                              "smoothgrad, gradcam, release")


def test_what_each_method_says_of_itself():
    release, gradcam, ig = (methods.saliency_method(n) for n in ("release", "gradcam", "integrated_gradients"))
    assert not release.takes_target and release.fixed_target == RELEASE_TARGET == release.check_target(None)
    assert all(methods.saliency_method(n).takes_target for n in methods.METHODS if n != "release")
    assert methods.saliency_method("saliency").check_target(None) == DEFAULT_TARGET
    assert [n for n in methods.METHODS if methods.saliency_method(n).uses_layer] == ["gradcam"]
    assert [n for n in methods.METHODS if methods.saliency_method(n).keeps_completeness] == ["integrated_gradients"]
    model = PooledNet()
    assert gradcam.key_options(MethodOptions(), model, 32) == {"layer": "pooled"}
    assert gradcam.label(model, 32) == "gradcam@pooled" and release.label(model, 32) == "release"
    options = MethodOptions(ig_steps=3, internal_batch_size=5, seed=2)
    assert ig.key_options(options, model, 32) == {"ig_steps": 3, "smoothgrad_samples": 16, "smoothgrad_stdev": 0.5,
                                                  "internal_batch_size": None, "seed": 2}
    assert methods.saliency_method("smoothgrad").key_options(options, model, 32) == ig.key_options(options, model, 32)
    assert methods.saliency_method("gradxinput").key_options(options, model, 32) == {}
    assert methods.saliency_method("smoothgrad").caption("x", model, 32, options) == "smoothgrad of x, seed 2"
    assert gradcam.metadata(model, 32) == {"gradcam_layer": {"name": "pooled", "size": [8, 8], "fallback": False}}


class PooledNet(nn.Module):
    """One spatial layer, an 4x4 average pool: Grad-CAM's only candidate."""

    def __init__(self):
        super().__init__()
        self.pooled = nn.AvgPool2d(4)
        self.head = nn.Linear(3, 6)

    def spatial_layers(self):
        return {"pooled": self.pooled}

    def layer_sizes(self, height, width):
        return {"pooled": (height // 4, width // 4)}

    def forward(self, x):
        return self.head(self.pooled(x).mean(dim=(2, 3)))


def test_the_by_name_functions_are_the_registrys_methods():
    model, x = PooledNet(), torch.randn(2, 3, 32, 32, generator=torch.Generator().manual_seed(0))
    for name in ("gradxinput", "gradcam", "release"):
        chosen = methods.saliency_method(name)
        torch.testing.assert_close(methods.saliency_maps(model, x, name, None), chosen.maps(model, x))
        torch.testing.assert_close(methods.attributions(model, x, name, None), chosen.attribute(model, x))
        assert methods.method_caption(name, None, model, 32) == chosen.caption(None, model, 32)


# ------------------------------------------------------------------ no method names compared outside the registry

#: The places outside ``explain.saliency_methods`` known to compare a method's name, and why they stay: none (the
#: app's frames view asks ``saliency_method(method).takes_target``).
KNOWN: set[tuple[str, str]] = set()


#: The modules the saliency methods' tuples are read from.
REGISTRY_MODULES = ("explain.saliency_methods", "explain.saliency")


def _method_comparisons(path: Path, rel: str) -> set[tuple[str, str]]:
    """(file, function) of every ==, !=, in, not in comparison of a method name (a str constant of ``METHODS``
    or a tuple/list/set of them) or of membership in the registry's ``*METHODS`` tuples (a name imported from it, or
    an attribute of the module imported under a name)."""
    tree = ast.parse(path.read_text())
    tuples, modules = set(), set()  # the names bound to the registry's tuples, and to its modules
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module in REGISTRY_MODULES:
            tuples |= {a.asname or a.name for a in node.names if a.name.endswith("METHODS")}
        elif isinstance(node, ast.ImportFrom) and node.module == "explain":
            modules |= {a.asname or a.name for a in node.names if f"explain.{a.name}" in REGISTRY_MODULES}
        elif isinstance(node, ast.Import):
            modules |= {a.asname for a in node.names if a.name in REGISTRY_MODULES and a.asname}
    found = set()

    def names(node: ast.AST) -> set[str]:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return {node.value}
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            return set().union(*(names(e) for e in node.elts)) if node.elts else set()
        return set()

    def registry_tuple(node: ast.AST) -> bool:
        if isinstance(node, ast.Name):
            return node.id in tuples
        return (isinstance(node, ast.Attribute) and node.attr.endswith("METHODS") and isinstance(node.value, ast.Name)
                and node.value.id in modules)

    def visit(node: ast.AST, function: str) -> None:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            function = node.name
        if isinstance(node, ast.Compare) and any(isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn))
                                                 for op in node.ops):
            operands = [node.left, *node.comparators]
            strings = set().union(*(names(o) for o in operands))
            if strings & set(methods.METHODS) or any(registry_tuple(o) for o in operands):
                found.add((rel, function))
        for child in ast.iter_child_nodes(node):
            visit(child, function)

    visit(tree, "<module>")
    return found


def method_comparisons(root: Path = ROOT) -> set[tuple[str, str]]:
    found = set()
    for package in ("explain", "views", "app"):
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            if rel != "explain/saliency_methods.py":
                found |= _method_comparisons(path, rel)
    return found


def test_no_method_name_is_compared_outside_the_registry():
    found = method_comparisons()
    assert found <= KNOWN, f"method names compared outside explain.saliency_methods: {sorted(found - KNOWN)}"
    assert KNOWN <= found, f"no longer compared there, take them out of KNOWN: {sorted(KNOWN - found)}"


def test_the_scan_sees_a_comparison(tmp_path):
    (tmp_path / "explain").mkdir()
    (tmp_path / "explain" / "x.py").write_text('def f(method):\n    return method == "gradcam"\n')
    (tmp_path / "views").mkdir()
    (tmp_path / "views" / "y.py").write_text("from explain.saliency_methods import SIGNED_METHODS\n\n\n"
                                             "def g(m):\n    return m in SIGNED_METHODS\n")
    (tmp_path / "app").mkdir()
    (tmp_path / "app" / "z.py").write_text("from explain import embeddings, saliency\n\n\n"
                                           "def h(m):\n    return m in saliency.METHODS\n\n\n"
                                           "def other(m):  # another registry's names: not the saliency methods\n"
                                           "    return m in embeddings.METHODS\n")
    assert method_comparisons(tmp_path) == {("explain/x.py", "f"), ("views/y.py", "g"), ("app/z.py", "h")}


@pytest.mark.parametrize("name", ["saliency", "sanity", "faithfulness", "distractors"])
def test_each_analysis_declares_its_command_once(name):
    import importlib

    from atloc.command import Command

    module = importlib.import_module(f"explain.{name}")
    assert isinstance(module.COMMAND, Command) and module.COMMAND.main is module.main
    assert not hasattr(module, "build_parser") and not hasattr(module, "cli")
    parser = module.COMMAND.parser()
    assert parser.prog == f"python -m explain.{name}"
    params = inspect.signature(module.main).parameters
    dests = {a.dest for a in parser._actions if a.dest != "help"}
    assert dests == set(params), (dests ^ set(params))


def _explain_imports(module: str) -> set[str]:
    """The explain modules ``module`` imports at its top, read from its source."""
    tree = ast.parse((ROOT / (module.replace(".", "/") + ".py")).read_text())
    found = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("explain."):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("explain.")}
    return found


def test_the_maps_code_version_covers_every_module_the_methods_are_made_of():
    from explain import cache_key as ck

    made_of, todo = set(), ["explain.saliency_methods", "explain.controls", "explain.saliency"]
    while todo:
        module = todo.pop()
        for name in _explain_imports(module) - made_of:
            made_of.add(name)
            todo.append(name)
    forward = set(ck.FORWARD_PASS)
    assert made_of - forward <= set(ck.COMPUTED_BY["sanity"]) | {"explain.render"}  # drawing is no part of a map
    assert set(ck.SALIENCY_METHOD_MODULES) <= set(ck.COMPUTED_BY["saliency"]) & set(ck.COMPUTED_BY["sanity"])
