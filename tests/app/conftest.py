"""A runs folder laid out as ``atloc demo`` leaves it: ``demo/atloc`` and ``demo/atloc-basic``, evaluated."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import link_copy

APP = Path(__file__).resolve().parents[2] / "app" / "main.py"


@pytest.fixture(scope="session")
def app_runs(trained_run, trained_basic_run, tmp_path_factory) -> Path:
    """Copies of the two tiny session runs, evaluated on LOOP1/LOOP2 (the Runs view reads metrics.json)."""
    from atloc.evaluate import evaluate_run

    folder = tmp_path_factory.mktemp("app-runs")
    for src, name in ((trained_run, "atloc"), (trained_basic_run, "atloc-basic")):
        dst = folder / "demo" / name
        link_copy(src, dst)
        evaluate_run(dst, sequences=["LOOP1", "LOOP2"], workers=0, progress=False)
    return folder


@pytest.fixture
def app_test(app_runs, monkeypatch):
    """``app_test(folder=app_runs) -> AppTest`` of app/main.py on a runs folder, run once."""
    from streamlit.testing.v1 import AppTest

    def make(folder: Path = app_runs):
        monkeypatch.setenv("ATLOC_APP_RUNS", str(folder))
        return AppTest.from_file(str(APP), default_timeout=180).run()

    return make
