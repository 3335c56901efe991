"""A runs folder laid out as ``atloc demo`` leaves it: ``demo/atloc`` and ``demo/atloc-basic``, evaluated."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import APP, evaluated_copies


@pytest.fixture(scope="session")
def app_runs(trained_run, trained_basic_run, tmp_path_factory) -> Path:
    """Copies of the two tiny session runs, evaluated on LOOP1/LOOP2 (the Runs view reads metrics.json)."""
    folder = tmp_path_factory.mktemp("app-runs")
    evaluated_copies({"atloc": trained_run, "atloc-basic": trained_basic_run}, folder / "demo")
    return folder


@pytest.fixture
def app_test(app_runs, monkeypatch):
    """``app_test(folder=app_runs) -> AppTest`` of app/main.py on a runs folder, run once."""
    from streamlit.testing.v1 import AppTest

    def make(folder: Path = app_runs):
        monkeypatch.setenv("ATLOC_APP_RUNS", str(folder))
        return AppTest.from_file(str(APP), default_timeout=180).run()

    return make
