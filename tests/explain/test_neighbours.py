"""Nearest training frames in feature space: a training frame finds itself first; distances sorted; bad input."""

from __future__ import annotations

import numpy as np
import pytest

from atloc.errors import AtLocError
from atloc.runs import open_run
from explain.cache import sequence_features, split_sequences
from explain.neighbours import nearest_training_frames


def test_a_training_frame_is_its_own_nearest_and_the_rest_are_sorted(atloc_run):
    run = open_run(atloc_run)
    seq = split_sequences(run, "train")[1]
    table = nearest_training_frames(run, seq, 5, k=4)
    first = table.iloc[0]
    assert first["frame"] == 5 and first["sequence"].startswith(seq) and first["feature_distance"] < 1e-3  # float32 rounding
    assert first["position_offset_m"] == pytest.approx(0) and first["rotation_offset_deg"] == pytest.approx(0, abs=1e-6)
    assert (np.diff(table["feature_distance"]) >= 0).all() and list(table["rank"]) == [1, 2, 3, 4]
    # the distances are those of the cached features, computed here by brute force
    feats = np.concatenate([sequence_features(run, s).attended for s in split_sequences(run, "train")])
    query = sequence_features(run, "LOOP1").attended[2]
    brute = np.sort(np.linalg.norm(feats - query, axis=1))[:3]
    np.testing.assert_allclose(nearest_training_frames(run, "LOOP1", 2, k=3)["feature_distance"], brute, rtol=1e-4)


def test_bad_frame_or_k(atloc_run):
    run = open_run(atloc_run)
    with pytest.raises(AtLocError, match="frame 500 is out of range"):
        nearest_training_frames(run, "LOOP1", 500)
    with pytest.raises(AtLocError, match="k 0: must be at least 1"):
        nearest_training_frames(run, "LOOP1", 0, k=0)
