"""Runs: the run directory, its schema (config and checkpoint format) and the one function that opens it.

This package sits below both training and evaluation: ``atloc.train`` writes
runs, ``atloc.evaluate``, the explain layer and the viewers read them, and
all of them use these modules, so reading a run never pulls in the trainer.

- ``atloc.runs.config``: ``TrainConfig`` (``config.json``)
- ``atloc.runs.checkpoint``: the checkpoint format (``last.pt``, ``best.pt``)
- ``atloc.runs.layout``: ``RunDir`` (paths), ``RunStats`` (``stats.json``)
- ``atloc.runs.data``: the frames a run trains, validates and tests on
- ``atloc.runs.open``: ``open_run``
"""

from atloc.runs.config import DataConfig, OptimConfig, TrainConfig
from atloc.runs.layout import RunDir, RunStats
from atloc.runs.open import Run, open_run

__all__ = ["DataConfig", "OptimConfig", "Run", "RunDir", "RunStats", "TrainConfig", "open_run"]
