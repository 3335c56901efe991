"""notebooks/quickstart.ipynb runs from top to bottom (nbclient), within a time budget, and is stored without outputs."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "quickstart.ipynb"
#: Seconds the whole notebook may take on a 2-core CI machine (measured: see tests/README.md).
BUDGET_S = 240

pytestmark = pytest.mark.slow


def test_notebook_is_stored_without_outputs():
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(not c.outputs and c.execution_count is None for c in code)


def test_notebook_runs_within_its_budget(tmp_path, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("ATLOC_NOTEBOOK_WORK", str(tmp_path / "work"))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    t0 = time.perf_counter()
    nbclient.NotebookClient(nb, timeout=BUDGET_S, kernel_name="python3", resources={"metadata": {"path": tmp_path}}
                            ).execute()
    took = time.perf_counter() - t0
    assert took < BUDGET_S
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 3  # saliency, feature distance, embedding
    assert (tmp_path / "work" / "runs" / "demo" / "atloc" / "metrics.json").is_file()
