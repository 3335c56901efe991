"""Which frames a run trains and validates on: never the test split by default."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atloc.data.datasets import tuple_indices
from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.errors import AtLocError
from atloc.runs import TrainConfig
from atloc.runs.data import VAL_BLOCK, holdout, open_split, training_and_validation, validation_source


def _index(lengths: list[int]) -> DatasetIndex:
    seqs = []
    for k, n in enumerate(lengths):
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, 0, 3] = np.arange(n)
        seqs.append(Sequence(f"seq{k}", np.arange(n, dtype=np.int64) + 1000 * k,
                             [Path(f"{k}/{i}.png") for i in range(n)], poses))
    return DatasetIndex("robotcar", Path("/data"), "s", "train", seqs, Intrinsics(1, 1, 1, 1, 2, 2))


@settings(max_examples=60, deadline=None)
@given(lengths=st.lists(st.integers(1, 400), min_size=1, max_size=5), fraction=st.floats(0.01, 0.5))
def test_holdout_partitions_every_sequence(lengths, fraction):
    index = _index(lengths)
    train, val = holdout(index, fraction)
    for k, n in enumerate(lengths):
        name = f"seq{k}"
        t = np.concatenate([s.frame_ids for s in train.sequences if s.name == name])
        v = np.concatenate([s.frame_ids for s in val.sequences if s.name == name] or [np.zeros(0, np.int64)])
        assert not set(t) & set(v)
        np.testing.assert_array_equal(np.sort(np.r_[t, v]), np.arange(n) + 1000 * k)  # nothing lost or added
        assert len(t) > 0
        if n >= 20:  # long enough for blocks: about the fraction is held out
            blocks = int(np.ceil(n / max(1, min(VAL_BLOCK, n // 10))))
            assert abs(len(v) / n - round(blocks * fraction) / blocks) < 0.12
    # each training piece is a run of consecutive frames, so tuples never jump a held-out block
    for s in train.sequences:
        assert (np.diff(s.frame_ids) == 1).all()
    tuples = tuple_indices(train)
    ids = np.concatenate([s.frame_ids for s in train.sequences])
    assert (np.abs(np.diff(ids[tuples], axis=1)) <= 10).all()


def test_holdout_blocks_sit_at_other_places_in_each_traversal():
    train, val = holdout(_index([240, 240, 240, 240]), 0.1)
    starts = [int(s.frame_ids[0] % 1000) for s in val.sequences]
    assert [len(s) for s in val.sequences] == [VAL_BLOCK] * 4
    assert len(set(starts)) == 4  # a stretch held out of one lap is trained on in the others


def test_default_validation_is_held_out_training_frames_never_test_frames(trained_run):
    cfg = TrainConfig.load(trained_run / "config.json")
    assert validation_source(cfg) == "holdout" and cfg.data.val_fraction == 0.1 and cfg.data.val_seqs is None
    train, val = training_and_validation(cfg)
    split = open_split(cfg.data, "train")
    test = open_split(cfg.data, "test")
    ids = lambda idx: {(s.name, int(i)) for s in idx.sequences for i in s.frame_ids}  # noqa: E731
    assert ids(val) and ids(val) <= ids(split) and not ids(val) & ids(train)
    assert not ids(val) & ids(test) and not {s.name for s in val.sequences} & {s.name for s in test.sequences}
    assert ids(train) | ids(val) == ids(split)
    rows = [r for r in (trained_run / "metrics.jsonl").read_text().splitlines()]
    assert all('"source": "holdout"' in r for r in rows)


def test_named_validation_sequences(trained_run):
    cfg = TrainConfig.load(trained_run / "config.json")
    first = open_split(cfg.data, "train").sequences[0].name
    cfg.data.val_seqs = [first]
    train, val = training_and_validation(cfg)
    assert [s.name for s in val.sequences] == [first] and first not in {s.name for s in train.sequences}
    assert validation_source(cfg) == "sequences"
    cfg.data.val_seqs = ["loop2"]  # an alias of a test sequence, in any case
    with pytest.raises(AtLocError, match="--val-seqs loop2: a test sequence"):
        training_and_validation(cfg)
    cfg.data.val_seqs = [s.name for s in open_split(cfg.data, "train").sequences]
    with pytest.raises(AtLocError, match="leaves no training sequence"):
        training_and_validation(cfg)
    cfg.data.val_seqs, cfg.data.val_fraction = None, 0.0
    assert training_and_validation(cfg)[1] is None and validation_source(cfg) == "none"
