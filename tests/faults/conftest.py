"""A private world per fault test: the tiny street's files and an evaluated run that reads them.

``world`` copies the dataset (under 1 MB) and the session run (``link_copy``:
checkpoints hard-linked), points the copy's config at the copied data and a
cache folder of its own, so a test may damage any file. ``snapshot`` and
``changes`` (tests/helpers.py, with ``World``) record what is on disk before a
command so a test can check that nothing written before was lost or changed.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.helpers import World, evaluated_copies, link_copy


@pytest.fixture(scope="session")
def evaluated_run(trained_run, tmp_path_factory) -> Path:
    """The session ``atloc`` run, evaluated on LOOP1 (metrics.json, predictions/). Read only: copy it."""
    return evaluated_copies({"atloc": trained_run}, tmp_path_factory.mktemp("faults"), ("LOOP1",))["atloc"]


@pytest.fixture
def world(tiny_street, evaluated_run, tmp_path) -> World:
    w = World(root=tmp_path, data=tmp_path / "data", run=tmp_path / "run", cache=tmp_path / "cache")
    shutil.copytree(tiny_street, w.data)
    link_copy(evaluated_run, w.run)
    w.edit_config(data__root=str(w.data), data__cache_dir=str(w.cache), out=str(w.run))
    return w
