"""explain.split_features: a split's features are its sequences' cached ones, in order; bad names list what exists."""

from __future__ import annotations

import numpy as np
import pytest

from atloc.errors import AtLocError
from atloc.runs import open_run
from explain.cache import sequence_features, split_sequences
from explain.cache_key import cache_key
from explain.split_features import check_feature, check_split, split_features


def test_bad_names_list_what_exists():
    with pytest.raises(AtLocError, match="features: attended, encoder"):
        check_feature("resnet")
    with pytest.raises(AtLocError, match="splits: test, train"):
        check_split("val")


def test_split_features_concatenate_the_cached_sequences_in_order(atloc_run):
    run = open_run(atloc_run)
    names = split_sequences(run, "train")
    parts = [sequence_features(run, s) for s in names]
    for feature in ("attended", "encoder"):
        data = split_features(run, "train", feature)
        assert len(data) == sum(len(p) for p in parts) and data.features.dtype == np.float32
        np.testing.assert_array_equal(data.features, np.concatenate([p.feature(feature) for p in parts]))
    for name in ("t_true", "q_true", "t_error_m", "r_error_deg"):
        np.testing.assert_array_equal(getattr(data, name), np.concatenate([getattr(p, name) for p in parts]))
    np.testing.assert_array_equal(data.sequence, np.repeat(np.arange(len(parts)), [len(p) for p in parts]))
    np.testing.assert_array_equal(data.frame, np.concatenate([np.arange(len(p)) for p in parts]))
    assert data.labels == [p.ref.label for p in parts]
    assert data.key() == [cache_key(p.ref) for p in parts]
    with pytest.raises(AtLocError, match="split 'val' does not exist"):
        split_features(run, "val")
