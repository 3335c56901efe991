"""The examples in the docstrings of the pure functions (geometry, statistics, the explain metrics) run and hold.

Every module in ``DOCTEST_MODULES`` must have at least one example (a listed module whose examples vanish
fails) and all of them must pass; a failure shows doctest's report: the file, line and function of the
example, its source, what it expected and what it got. Every public function of ``atloc.geometry`` needs an
example of its own, so a new geometry function comes with one.
"""

from __future__ import annotations

import doctest
import importlib
import inspect
import io
from types import ModuleType

import pytest

#: Modules whose docstring examples run as tests.
DOCTEST_MODULES = (
    "atloc.geometry",
    "atloc.data.rigid",
    "atloc.data.stats",
    "atloc.data.aliases",
    "explain.intervals",
    "explain.curves",
    "explain.similarity",
    "explain.embedding_metrics",
    "explain.saliency_methods",
    "explain.saliency_targets",
    "explain.map_normalisation",
    "explain.method_options",
    "explain.deletion_orders",
    "explain.imputation",
    "explain.faithfulness_curves",
    "explain.faithfulness_metrics",
    "explain.sanity_verdict",
    "explain.distractor_stats",
)

OPTIONS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


class _Finder(doctest.DocTestFinder):
    """doctest's finder, giving a decorated function (``functools.wraps``, as ``atloc.geometry``'s
    ``_array_api``) the line of its own docstring: doctest takes the wrapper's, so a failure's line pointed
    into the decorator."""

    def _find_lineno(self, obj, source_lines):
        return super()._find_lineno(inspect.unwrap(obj) if inspect.isfunction(obj) else obj, source_lines)


def run_examples(module: ModuleType) -> tuple[doctest.TestResults, str]:
    """What ``doctest.testmod(module)`` does, and its report of each failed example (file, line, function,
    source, expected, got)."""
    report = io.StringIO()
    runner = doctest.DocTestRunner(optionflags=OPTIONS, verbose=False)
    for test in _Finder().find(module, module.__name__):
        runner.run(test, out=report.write)
    return doctest.TestResults(runner.failures, runner.tries), report.getvalue()


def public_functions(module: ModuleType) -> list[str]:
    """The names of the functions defined in ``module`` itself whose names do not start with an underscore."""
    return [name for name, obj in vars(module).items()
            if inspect.isfunction(obj) and not name.startswith("_") and obj.__module__ == module.__name__]


def functions_without_examples(module: ModuleType) -> list[str]:
    parser = doctest.DocTestParser()
    return [name for name in public_functions(module)
            if not parser.get_examples(inspect.getdoc(getattr(module, name)) or "")]


@pytest.mark.parametrize("name", DOCTEST_MODULES)
def test_docstring_examples_pass(name):
    results, report = run_examples(importlib.import_module(name))
    assert results.attempted >= 1, f"{name} lists no docstring examples any more"
    assert results.failed == 0, f"{results.failed} of {results.attempted} examples of {name} failed:\n{report}"


def test_every_public_geometry_function_has_an_example():
    geometry = importlib.import_module("atloc.geometry")
    assert public_functions(geometry), "atloc.geometry: no public functions found"
    missing = functions_without_examples(geometry)
    assert not missing, f"public functions of atloc.geometry without a docstring example: {', '.join(missing)}"
