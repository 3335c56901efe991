"""Runs the viewers read: the tiny session runs, evaluated once, with explain caches for LOOP1.

``views_runs`` holds ``atloc`` (LOOP1 and LOOP2 evaluated, features and
gradient x input saliency of LOOP1 cached) and ``atloc-basic`` (LOOP1 and
LOOP2 evaluated) side by side in one folder, as ``atloc demo`` leaves them.
Their checkpoints are hard links to the session runs' (``link_copy``); everything the
tests write goes into the copies.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.conftest import link_copy

os.environ["RERUN_ANALYTICS"] = "off"  # never phone home from tests

REAL_LOOP = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "robotcar" / "loop"
REAL_SEQ = "2014-06-26-08-53-56"


@pytest.fixture(scope="session")
def views_runs(trained_run, trained_basic_run, tmp_path_factory) -> dict[str, Path]:
    from atloc.evaluate import evaluate_run
    from atloc.runs import open_run
    from explain.cache import open_sequence, sequence_features
    from explain.saliency import sequence_saliency

    folder = tmp_path_factory.mktemp("views-runs")
    runs = {"atloc": link_copy(trained_run, folder / "atloc"),
            "atloc-basic": link_copy(trained_basic_run, folder / "atloc-basic")}
    for path in runs.values():
        evaluate_run(path, sequences=["LOOP1", "LOOP2"], workers=0, progress=False)
    opened = open_run(runs["atloc"])
    ref = open_sequence(opened, "LOOP1")
    sequence_features(opened, ref)
    sequence_saliency(ref, "gradxinput", "t_norm", frames=list(range(0, len(ref), 2)))  # every other frame
    return runs


@pytest.fixture(scope="session")
def real_loop() -> Path:
    """The real RobotCar LOOP pose files, or a skip naming where they were looked for."""
    if not (REAL_LOOP / REAL_SEQ / "gps" / "ins.csv").is_file():
        pytest.skip(f"real RobotCar LOOP files not found under {REAL_LOOP} (expected <repo>/../shared/data)")
    return REAL_LOOP


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def ins_heading_enu(seq_dir: Path, timestamps: np.ndarray) -> np.ndarray:
    """The vehicle's heading at each image (east, north, up unit vectors) straight from ins.csv's yaw column.

    Independent of the code under test: yaw is measured from north towards
    east, so the heading is (sin yaw, cos yaw, 0); the INS row nearest each
    timestamp is used.
    """
    ins = pd.read_csv(seq_dir / "gps" / "ins.csv", usecols=["timestamp", "yaw"])
    t = ins["timestamp"].to_numpy()
    k = np.clip(np.searchsorted(t, timestamps), 0, len(t) - 1)
    yaw = ins["yaw"].to_numpy()[k]
    return np.stack([np.sin(yaw), np.cos(yaw), np.zeros_like(yaw)], axis=1)
