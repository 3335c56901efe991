"""Regression or retrieval: k-NN poses against hand-computed means, distances to a known path, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from atloc.errors import AtLocError
from atloc.geometry import rotation_error_deg
from atloc.runs import open_run
from explain import retrieval as ret
from explain.cache import sequence_features
from explain.split_features import split_features


def _quat_z(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_quat(scalar_first=True)


def test_knn_pose_is_the_mean_position_and_the_middle_rotation():
    t_ref = np.array([[0.0, 0, 0], [2.0, 0, 0], [0.0, 4, 0], [10.0, 10, 10]])
    q_ref = np.stack([_quat_z(-30), _quat_z(30), _quat_z(0), _quat_z(90)])
    t, q = ret.knn_poses(np.array([[0, 1, 2], [3, 3, 3]]), t_ref, q_ref)
    np.testing.assert_allclose(t[0], [2 / 3, 4 / 3, 0])
    # rotations -30, +30 and 0 degrees about z average to 0; three copies of one rotation give it back
    assert rotation_error_deg(q[:1], _quat_z(0)[None])[0] == pytest.approx(0, abs=1e-6)
    assert rotation_error_deg(q[1:], _quat_z(90)[None])[0] == pytest.approx(0, abs=1e-6)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1)


def test_trajectory_distance_to_the_nearest_segment_of_any_path():
    paths = [np.array([[0.0, 0, 0], [10, 0, 0]]), np.array([[0.0, 5, 0], [0, 15, 0]])]
    points = np.array([[5.0, 1, 0], [0, 20, 0], [-3, 4, 0], [5, 0, 0]])
    np.testing.assert_allclose(ret.trajectory_distance(points, paths), [1, 5, np.hypot(3, 1), 0])
    with pytest.raises(AtLocError):
        ret.trajectory_distance(points, [])


def test_frame_table_against_the_cache_and_brute_force(atloc_run):
    run = open_run(atloc_run)
    train = split_features(run, "train")
    table = ret.frame_table(run, "LOOP1", train, k=3)
    f = sequence_features(run, "LOOP1")
    np.testing.assert_allclose(table["regression_t_m"], f.t_error_m)
    # 1-NN by brute force in the attended feature space
    nn = np.argmin(np.linalg.norm(train.features[None] - f.attended[:, None], axis=-1), axis=1)
    np.testing.assert_allclose(table["nn1_t_m"], np.linalg.norm(f.t_true - train.t_true[nn], axis=1), rtol=1e-6)
    # the 3-NN position is the mean of the 3 nearest training positions
    near = np.argsort(np.linalg.norm(train.features[None] - f.attended[:, None], axis=-1), axis=1)[:, :3]
    knn_t = train.t_true[near].mean(axis=1)
    np.testing.assert_allclose(table["knn_t_m"], np.linalg.norm(f.t_true - knn_t, axis=1), rtol=1e-6)
    assert (table["truth_to_training_m"] >= 0).all() and (table["prediction_to_training_m"] >= 0).all()


def test_a_training_sequence_retrieves_itself(atloc_run):
    """Queried with a training sequence, 1-NN finds each frame itself: zero error, regression never better."""
    run = open_run(atloc_run)
    train = split_features(run, "train")
    first = train.refs[0].name
    _, summary = ret.run_retrieval(run, [first], k=1)
    s = summary["overall"]
    assert s["nn1_median_t_m"] == pytest.approx(0, abs=1e-9) and s["knn_median_t_m"] == pytest.approx(0, abs=1e-9)
    assert s["regression_beats_nn1"] == 0.0
    assert s["truth_to_training_median_m"] == pytest.approx(0, abs=1e-6)


def test_cli_on_two_runs(atloc_run, basic_run, tmp_path, capsys):
    out = ret.main([atloc_run, basic_run], ["LOOP1", "LOOP2"], k=3, out=tmp_path / "ret")
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["runs"]) == {"atloc", "atloc-basic"} and summary["k"] == 3
    per_run = summary["runs"]["atloc"]
    assert {"overall"} < set(per_run) and per_run["overall"]["frames"] == sum(
        v["frames"] for k, v in per_run.items() if k != "overall")
    frames = pd.read_csv(out / "frames_atloc.csv")
    assert per_run["overall"]["regression_median_t_m"] == pytest.approx(frames["regression_t_m"].median())
    assert (out / "retrieval.png").stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "1-NN median t (m)" in printed and "k-NN median t (m)" in printed


def test_bad_k(atloc_run):
    with pytest.raises(AtLocError, match="k 0: must be at least 1"):
        ret.run_retrieval(open_run(atloc_run), ["LOOP1"], k=0)
