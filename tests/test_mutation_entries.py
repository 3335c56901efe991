"""Every entry of scripts/mutation_check.py still names code that exists: a rewritten line leaves its entry
mutating nothing, and the tests it names then guard nothing (seven such entries had piled up unnoticed)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _mutation_check():
    spec = importlib.util.spec_from_file_location("mutation_check", ROOT / "scripts" / "mutation_check.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_mutation_entry_names_code_that_occurs_once(tmp_path, monkeypatch):
    mc = _mutation_check()
    assert mc.stale() == {}
    # and the check itself sees a rewritten line: an entry over a copy of its file without that line is stale
    name, (file, old, new, tests) = next(iter(mc.MUTATIONS.items()))
    copy = tmp_path / file
    copy.parent.mkdir(parents=True)
    copy.write_text((ROOT / file).read_text().replace(old, "# rewritten\n"))
    monkeypatch.setattr(mc, "SRC", tmp_path)
    assert mc.stale([name]) == {name: 0}
