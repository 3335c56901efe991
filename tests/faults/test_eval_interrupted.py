"""An ``atloc eval`` stopped after some of its predictions CSVs but before ``metrics.json``: every file is whole,
and the CSVs the table no longer describes are named (``RunDir.predictions_not_in_metrics``) by the viewers and
the app, until the next complete evaluation."""

from __future__ import annotations

import logging

import pytest
import torch

import atloc.evaluate
from atloc.evaluate import evaluate_run
from atloc.fileio import atomic_path
from atloc.runs import RunDir

pytestmark = pytest.mark.slow


def _other_weights(world) -> str:
    """A checkpoint of the same run with nudged weights: other predictions, same frames."""
    ck = torch.load(world.run / "checkpoints" / "best.pt", map_location="cpu", weights_only=True)
    ck["model_state_dict"] = {k: v + 0.05 if v.is_floating_point() else v for k, v in ck["model_state_dict"].items()}
    path = world.root / "nudged.pt"
    with atomic_path(path) as tmp:
        torch.save(ck, tmp)
    return str(path)


def test_csvs_newer_than_the_metrics_are_named_until_the_next_evaluation(world, monkeypatch, caplog):
    run = RunDir(world.run)
    assert run.predictions_not_in_metrics() == []  # the session's evaluation: the CSV is the one in the table
    before = run.metrics.read_bytes()
    nudged = _other_weights(world)

    real = atloc.evaluate.write_json_atomic

    def killed_before_the_metrics(path, obj, **kw):
        if path == run.metrics:
            raise KeyboardInterrupt  # stands in for a kill between the last CSV and metrics.json
        return real(path, obj, **kw)

    monkeypatch.setattr(atloc.evaluate, "write_json_atomic", killed_before_the_metrics)
    with pytest.raises(KeyboardInterrupt):
        evaluate_run(world.run, sequences=["LOOP1"], checkpoint=nudged, workers=0, progress=False)
    monkeypatch.setattr(atloc.evaluate, "write_json_atomic", real)
    assert run.metrics.read_bytes() == before  # the old table, whole
    loop1 = next(run.predictions.glob("LOOP1_*.csv"))
    assert run.predictions_not_in_metrics() == [loop1]

    # the viewers say so
    from views.trajectory import open_run_view

    with caplog.at_level(logging.WARNING, logger="views.trajectory"):
        open_run_view(world.run, "LOOP1", images=False)
    assert any(str(loop1) in r.getMessage() and "atloc eval" in r.getMessage() for r in caplog.records)

    # and so does the app's Runs view, beside the table
    from streamlit.testing.v1 import AppTest

    from tests.helpers import APP, link_copy

    folder = world.root / "runs"
    link_copy(world.run, folder / "atloc")  # the app refuses symlinks that leave its folder
    monkeypatch.setenv("ATLOC_APP_RUNS", str(folder))
    at = AppTest.from_file(str(APP), default_timeout=180).run()
    assert not at.exception
    assert any(loop1.name in w.value for w in at.warning)

    # a complete evaluation makes them agree again
    evaluate_run(world.run, sequences=["LOOP1"], checkpoint=nudged, workers=0, progress=False)
    assert run.predictions_not_in_metrics() == []
