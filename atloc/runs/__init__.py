"""Runs: the run directory, its schema (config and checkpoint format) and the one function that opens it.

This package sits below both training and evaluation: ``atloc.train`` writes
runs, ``atloc.evaluate``, the explain layer and the viewers read them, and
all of them use these modules, so reading a run never pulls in the trainer.

- ``atloc.runs.config``: ``TrainConfig`` (``config.json``)
- ``atloc.runs.checkpoint``: the checkpoint format (``last.pt``, ``best.pt``)
- ``atloc.runs.run_dir``: ``RunDir`` (paths), ``RunStats`` (``stats.json``)
- ``atloc.runs.data``: the frames a run trains, validates and tests on
- ``atloc.runs.open``: ``open_run``
"""


from __future__ import annotations

import importlib

#: Public name -> the module defining it; imported on first use, so ``atloc.runs.config`` (which the CLI's
#: parsers read) does not pull torch in through ``atloc.runs.open`` (1.3 s measured: tests/test_layers.py
#: ``DYNAMIC_IMPORTS``, which checks these against the layers).
_EXPORTS = {"DataConfig": "config", "OptimConfig": "config", "TrainConfig": "config", "RunDir": "run_dir",
            "RunStats": "run_dir", "Run": "open", "open_run": "open"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"atloc.runs.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'atloc.runs' has no attribute {name!r}")
