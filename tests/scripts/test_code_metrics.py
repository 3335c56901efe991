"""scripts/code_metrics.py counts what a tiny tree of known content holds, exactly, and writes its JSON."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

TREE = {
    "atloc/__init__.py": "",
    # 12 lines, 9 of them code (a docstring line counts as code; the comment and two blank lines do not)
    "atloc/x.py": '''"""Readers."""
# the reader of a kind


def load(kind):
    import json
    from atloc.x import helper
    if kind == "robotcar":
        return json
    return helper
def helper():
    return 1
''',
    "atloc/tool.py": '''import argparse


def build_parser():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seq", nargs="+")
    return parser


def cli(argv=None):
    return build_parser().parse_args(argv)


if __name__ == "__main__":
    cli()
''',
    # in-function imports under atloc/cli count in the total only (one in a method, one deeper, in its try);
    # a dict key of a method name, a comparison against a tuple of strings
    "atloc/cli/run.py": '''import importlib


class Command:
    def run(self, name):
        from explain import saliency
        try:
            import yaml
        except ImportError:
            yaml = None
        return importlib.import_module(name), {"gradcam": 1}, name in ("release", "torchvision")
''',
    "benchmarks/b.py": "x = 1\n\n# done\n",
    "notes/ignored.py": "import os\n",
}


@pytest.fixture(scope="module")
def cm():
    spec = importlib.util.spec_from_file_location("code_metrics", ROOT / "scripts" / "code_metrics.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def tree(tmp_path) -> Path:
    for name, text in TREE.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    (tmp_path / "atloc" / "__pycache__").mkdir()
    (tmp_path / "atloc" / "__pycache__" / "stale.py").write_text("def f():\n    import os\n")
    return tmp_path


def test_the_numbers_of_a_known_tree(cm, tree):
    m = cm.measure(tree)
    assert m["lines"]["atloc"] == {"files": 4, "lines": 12 + 15 + 11, "code": 9 + 9 + 9}
    assert m["lines"]["benchmarks"] == {"files": 1, "lines": 3, "code": 1}
    assert m["lines"]["explain"] == m["lines"]["tests"] == {"files": 0, "lines": 0, "code": 0}
    # the empty __init__.py has no row: a table lists non-zero counts only
    assert m["longest_files"] == [["atloc/tool.py", 15], ["atloc/x.py", 12], ["atloc/cli/run.py", 11]]
    assert m["longest_functions"] == [["atloc/cli/run.py:Command.run", 7], ["atloc/x.py:load", 6],
                                      ["atloc/tool.py:build_parser", 4], ["atloc/tool.py:cli", 2],
                                      ["atloc/x.py:helper", 2]]
    assert m["imports"] == {"in_function_imports": 4, "outside_cli": 2, "own": 1, "dynamic_imports": 1,
                            "per_file": [["atloc/cli/run.py", 2], ["atloc/x.py", 2]]}
    assert m["strings"] == {"format": 1, "method": 1, "method_release_only": 1, "total": 2,
                            "dict_keys": {"format": 0, "method": 1, "method_release_only": 0},
                            "per_file": [["atloc/cli/run.py", 1], ["atloc/x.py", 1]]}
    assert m["seq"] == {"count": 1, "per_package": {"atloc": 1}, "arities": {"+": 1}, "dests": {"seq": 1}}
    assert m["triplet_modules"] == ["atloc/tool.py"]
    assert m["unparsed"] == []


def test_seq_arity_and_dest_and_the_main_guard(cm):
    import ast
    calls = ['p.add_argument("--seq")', 'p.add_argument("--seq", required=True, dest="sequences")',
             'p.add_argument("--seq", nargs="*")', 'p.add_argument("--sequence")', 'add_argument("--seq")']
    assert [cm.seq_flag(ast.parse(c).body[0].value) for c in calls] == [
        ("1", "seq"), ("1 required", "sequences"), ("*", "seq"), None, None]
    module = "def build_parser(): pass\ndef cli(): pass\nif '__main__' == __name__: cli()\n"
    assert cm.has_triplet(ast.parse(module))
    assert not cm.has_triplet(ast.parse(module.replace("def cli", "def main")))
    assert not cm.has_triplet(ast.parse("class A:\n" + "".join("    " + x + "\n" for x in module.splitlines())))


def test_main_writes_the_report_and_the_json(cm, tree, capsys):
    out = tree / "out" / "metrics.json"
    assert cm.main(["--root", str(tree), "--json", str(out), "--no-duplicates"]) == 0
    report = capsys.readouterr().out
    assert "- outside atloc/cli: 2, of which of the project's own packages: 1" in report
    assert "- `--seq` declared 1 times (atloc 1)" in report
    assert "not measured (--no-duplicates)" in report
    data = json.loads(out.read_text())
    assert data["root"] == str(tree) and data["imports"]["own"] == 1 and "duplicates" not in data
    assert [p.name for p in out.parent.iterdir()] == ["metrics.json"]  # no temp file left


def test_a_missing_duplicates_command_is_said(cm, tree, monkeypatch):
    monkeypatch.setenv("PATH", str(tree / "nowhere"))
    assert cm.duplicates_line(tree) == "not measured: the duplicates command is not on PATH"
