import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.data.stats import MIN_STD, PoseStats
from atloc.errors import DatasetError


def _index(positions: np.ndarray, split_at: int = 2) -> DatasetIndex:
    T = np.tile(np.eye(4), (len(positions), 1, 1))
    T[:, :3, 3] = positions
    seqs = [Sequence(f"s{i}", np.arange(len(T[a:b])), [], T[a:b]) for i, (a, b) in
            enumerate([(0, split_at), (split_at, len(T))])]
    return DatasetIndex("robotcar", Path("/r"), "x", "train", seqs, Intrinsics(1, 1, 0, 0, 2, 2))


def test_from_index_is_population_mean_and_std_over_all_sequences():
    t = np.array([[5.7e6, 6.2e5, 100.0], [5.7e6 + 10, 6.2e5 - 4, 101.0], [5.7e6 + 3, 6.2e5 + 1, 99.0], [5.7e6, 6.2e5, 100.5]])
    s = PoseStats.from_index(_index(t))
    np.testing.assert_allclose(s.t_mean, t.mean(0))
    np.testing.assert_allclose(s.t_std, t.std(0, ddof=0))
    assert s.t_mean.dtype == np.float64 and s.t_mean.shape == (3,)


def test_identity_is_no_normalisation():
    s = PoseStats.identity()
    t = np.array([[1.0, -2.0, 3.0]])
    np.testing.assert_array_equal(s.normalize(t), t)
    np.testing.assert_array_equal(s.denormalize(t), t)


def test_zero_std_axis_gets_one_not_inf():
    t = np.array([[1.0, 2.0, 50.0], [3.0, 2.0, 50.0], [5.0, 2.0, 50.0]])  # y and z constant
    s = PoseStats.from_index(_index(t))
    assert s.t_std[1] == 1.0 and s.t_std[2] == 1.0 and s.t_std[0] > MIN_STD
    out = s.normalize(t)
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out[:, 1:], 0.0)


def test_torch_and_numpy_batched_shapes():
    s = PoseStats(np.array([10.0, -5.0, 2.0]), np.array([2.0, 4.0, 0.5]))
    x = torch.randn(4, 3, 3, dtype=torch.float32, requires_grad=True)
    y = s.normalize(x)
    assert y.dtype == torch.float32 and y.shape == x.shape
    y.sum().backward()  # differentiable
    torch.testing.assert_close(s.denormalize(y), x)
    np.testing.assert_allclose(s.normalize(np.array([12.0, -1.0, 2.5])), [1.0, 1.0, 1.0])


@settings(max_examples=30, deadline=None)
@given(
    t=arrays(np.float64, st.tuples(st.integers(1, 5), st.just(3)), elements=st.floats(-1e7, 1e7)),
    mean=arrays(np.float64, 3, elements=st.floats(-1e7, 1e7)),
    std=arrays(np.float64, 3, elements=st.floats(1e-3, 1e3)),
)
def test_denormalize_inverts_normalize(t, mean, std):
    s = PoseStats(mean, std)
    np.testing.assert_allclose(s.denormalize(s.normalize(t)), t, rtol=1e-9, atol=1e-6)


def test_dict_and_json_round_trip(tmp_path):
    s = PoseStats(np.array([5736292.98, 620253.03, 110.56]), np.array([110.86, 98.54, 1.38]))
    assert PoseStats.from_dict(json.loads(json.dumps(s.to_dict()))).to_dict() == s.to_dict()
    path = s.save(tmp_path / "run" / "pose_stats.json")
    PoseStats(np.zeros(3), np.ones(3)).save(path)  # overwrite in place
    s.save(path)
    back = PoseStats.load(path)
    np.testing.assert_array_equal(back.t_mean, s.t_mean)
    np.testing.assert_array_equal(back.t_std, s.t_std)
    assert sorted(p.name for p in path.parent.iterdir()) == ["pose_stats.json"]  # no temp file left


def test_bad_stats_files_name_the_file(tmp_path):
    path = tmp_path / "pose_stats.json"
    with pytest.raises(DatasetError, match=str(path)):
        PoseStats.load(path)
    path.write_text("{not json")
    with pytest.raises(DatasetError, match=str(path)):
        PoseStats.load(path)
    path.write_text(json.dumps({"t_mean": [1, 2], "t_std": [1, 1, 1]}))
    with pytest.raises(DatasetError, match=str(path)):
        PoseStats.load(path)
    path.write_text(json.dumps({"t_mean": [1, 2, 3]}))
    with pytest.raises(DatasetError, match=str(path)):
        PoseStats.load(path)
    with pytest.raises(DatasetError, match="NaN"):
        PoseStats(np.array([np.nan, 0, 0]), np.ones(3))


def test_empty_index_is_an_error():
    with pytest.raises(DatasetError):
        PoseStats.from_index(DatasetIndex("7scenes", Path("/r"), "x", "train", [], Intrinsics(1, 1, 0, 0, 2, 2)))


def test_an_axis_flat_relative_to_the_others_is_not_blown_up():
    s = PoseStats(np.zeros(3), np.array([36.8, 27.1, 0.007]))  # mm jitter of altitude on a 100 m loop
    assert s.t_std.tolist() == [36.8, 27.1, 1.0]
    real = PoseStats(np.zeros(3), np.array([110.9, 98.5, 1.38]))  # real RobotCar LOOP: all kept
    assert real.t_std.tolist() == [110.9, 98.5, 1.38]
