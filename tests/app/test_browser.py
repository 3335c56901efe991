"""The app in a real browser: Debian's chromium driven by playwright, the app served on 127.0.0.1.

Skips with its reason where chromium or playwright is missing (``.ci/run``
installs both). ``ATLOC_SCREENSHOTS=DIR`` keeps a screenshot of every view
there, and ``ATLOC_SCREENSHOT_RUNS=DIR`` serves that runs folder instead of
the tiny test runs (the README's pictures: the demo's runs).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.helpers import APP, free_port

CHROMIUM = Path("/usr/bin/chromium")
VIEWS = ("Runs", "Frames", "Feature distance", "Embeddings", "Trajectories")

pytestmark = pytest.mark.slow


@pytest.fixture
def served_app(app_runs, tmp_path):
    """``streamlit run app/main.py -- --runs DIR`` on 127.0.0.1 and a free port; yields the URL."""
    runs = Path(os.environ.get("ATLOC_SCREENSHOT_RUNS", app_runs))
    port = free_port()
    log = (tmp_path / "streamlit.log").open("w")
    proc = subprocess.Popen([sys.executable, "-m", "streamlit", "run", str(APP), "--server.headless", "true",
                             "--server.address", "127.0.0.1", "--server.port", str(port),
                             "--browser.gatherUsageStats", "false", "--", "--runs", str(runs)],
                            stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(120):
            try:
                with urllib.request.urlopen(f"{url}/_stcore/health", timeout=1) as r:
                    if r.status == 200:
                        break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail(f"streamlit did not answer on {url}: {(tmp_path / 'streamlit.log').read_text()[-2000:]}")
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_the_app_draws_in_chromium(served_app, tmp_path):
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium; .ci/run does it)")
    playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install playwright)")
    shots = Path(os.environ.get("ATLOC_SCREENSHOTS", tmp_path / "shots"))
    shots.mkdir(parents=True, exist_ok=True)
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(served_app)
        page.get_by_role("heading", name="Runs").wait_for(timeout=120_000)
        page.locator("[data-testid='stDataFrame']").first.wait_for(timeout=60_000)
        page.screenshot(path=str(shots / "runs.png"), full_page=True)
        page.get_by_text("Frames", exact=True).click()
        page.get_by_role("heading", name="Frames").wait_for(timeout=120_000)
        images = page.locator("[data-testid='stImage'] img")
        images.nth(2).wait_for(timeout=120_000)
        assert images.count() >= 3
        # an image drew: the browser decoded it to a real size
        assert page.evaluate("img => img.naturalWidth", images.first.element_handle()) > 0
        page.locator("[data-testid='stVegaLiteChart'] canvas, [data-testid='stVegaLiteChart'] svg").first.wait_for(
            timeout=60_000)
        page.wait_for_timeout(1000)
        page.screenshot(path=str(shots / "frames.png"), full_page=True)
        for view in VIEWS[2:]:
            page.get_by_text(view, exact=True).click()
            page.get_by_role("heading", name=view).wait_for(timeout=120_000)
            page.wait_for_timeout(1500)
            page.screenshot(path=str(shots / f"{view.lower().replace(' ', '_')}.png"), full_page=True)
        browser.close()
    for name in ("runs", "frames", "feature_distance", "embeddings", "trajectories"):
        assert (shots / f"{name}.png").stat().st_size > 20_000, name
