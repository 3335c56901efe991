"""Runs the viewers read: the tiny session runs, evaluated once, with explain caches for LOOP1.

``views_runs`` holds ``atloc`` (LOOP1 and LOOP2 evaluated, features and
gradient x input saliency of LOOP1 cached) and ``atloc-basic`` (LOOP1 and
LOOP2 evaluated) side by side in one folder, as ``atloc demo`` leaves them.
Their checkpoints are hard links to the session runs' (``link_copy``); everything the
tests write goes into the copies. The real LOOP files are ``real_loop`` (tests/conftest.py).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.helpers import evaluated_copies

os.environ["RERUN_ANALYTICS"] = "off"  # never phone home from tests


@pytest.fixture(scope="session")
def views_runs(trained_run, trained_basic_run, tmp_path_factory) -> dict[str, Path]:
    from atloc.runs import open_run
    from explain.cache import open_sequence, sequence_features
    from explain.saliency import sequence_saliency

    folder = tmp_path_factory.mktemp("views-runs")
    runs = evaluated_copies({"atloc": trained_run, "atloc-basic": trained_basic_run}, folder)
    opened = open_run(runs["atloc"])
    ref = open_sequence(opened, "LOOP1")
    sequence_features(opened, ref)
    sequence_saliency(ref, "gradxinput", "t_norm", frames=list(range(0, len(ref), 2)))  # every other frame
    return runs
