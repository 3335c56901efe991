"""Every analysis and view writes inside its run (``RUN/explain``, ``RUN/views``) and the run's image cache,
nowhere else: not the working directory, not the dataset, not the run's own files from training and
evaluation. (The app reads only under its runs folder: tests/app/test_app.py.)"""

from __future__ import annotations

import importlib

import pytest

from tests.helpers import changes, snapshot

pytestmark = pytest.mark.slow

COMMANDS = {
    "explain.cache": ["--seq", "LOOP1"],
    "explain.saliency": ["--seq", "LOOP1", "--pngs", "2"],
    "explain.attention": ["--seq", "LOOP1", "--frames", "0", "5"],
    "explain.distractors": ["--seq", "LOOP1"],
    "explain.feature_distance": ["--seq", "LOOP1"],
    "explain.neighbours": ["--seq", "LOOP1", "--frame", "3"],
    "explain.retrieval": ["--seq", "LOOP1"],
    "explain.robustness": ["--seq", "LOOP1"],
    "explain.embeddings": ["--method", "tsne"],
    "views.rerun_view": ["--seq", "LOOP1"],
}
NO_PROGRESS = {"explain.attention", "explain.neighbours", "explain.retrieval", "explain.robustness"}


def test_every_analysis_and_view_writes_inside_its_run_only(world, tmp_path_factory, monkeypatch, capsys):
    elsewhere = tmp_path_factory.mktemp("working-directory")
    monkeypatch.chdir(elsewhere)
    before = snapshot(world.root)
    wrote = {}
    for module, extra in COMMANDS.items():
        mark = snapshot(world.root)
        progress = [] if module in NO_PROGRESS else ["--no-progress"]
        code = importlib.import_module(module).COMMAND.cli(["--run", str(world.run), *extra, *progress])
        assert code == 0, (module, capsys.readouterr().err)
        wrote[module] = sorted(set(snapshot(world.root)) - set(mark))
    assert list(elsewhere.iterdir()) == [], "something was written into the working directory"
    assert changes(before, world.root, allowed_new=("run/explain/", "run/views/", "cache/")) == []
    for module in ("explain.saliency", "explain.feature_distance", "explain.embeddings", "views.rerun_view"):
        assert wrote[module], f"{module} wrote nothing: the check above would be empty"
