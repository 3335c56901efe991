"""The metric path on made-up network outputs, against answers computed by hand.

Two sequences; translation normalised with a mean and per-axis std unlike
the test frames'; predictions 3-4-5 m off and 90 degrees turned; a training
mean far from the test mean, so a baseline taken from the wrong mean shows.
"""

from pathlib import Path

import numpy as np
import pytest

from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.data.stats import PoseStats
from atloc.pose_metrics import FramePoses, format_table, sequence_metrics
from atloc.runs.predictions import read_predictions_csv, write_predictions_csv
from atloc.geometry import qlog

STATS = PoseStats(t_mean=np.array([1000.0, -500.0, 20.0]), t_std=np.array([10.0, 5.0, 2.0]))
TRAIN_MEAN = np.array([1000.0, -500.0, 20.0])


def _yaw(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def _index() -> DatasetIndex:
    """Sequence A: 3 frames at 1100, -500, 20 + (i, 0, 0) with yaw 0; sequence B: 2 frames, yaw 30."""
    def seq(name, positions, yaw):
        poses = np.tile(np.eye(4), (len(positions), 1, 1))
        poses[:, :3, :3] = _yaw(yaw)
        poses[:, :3, 3] = positions
        return Sequence(name, np.arange(len(positions), dtype=np.int64) * 100 + 7,
                        [Path(f"{name}/{i}.png") for i in range(len(positions))], poses)

    a = seq("seq-a", np.array([[1100.0, -500, 20], [1101, -500, 20], [1102, -500, 20]]), 0.0)
    b = seq("seq-b", np.array([[1000.0, -440, 20], [1000, -440, 26]]), 30.0)
    return DatasetIndex("robotcar", Path("/x"), "s", "test", [a, b], Intrinsics(1, 1, 1, 1, 2, 2),
                        aliases={"LOOP9": "seq-b"})


def _outputs(index: DatasetIndex) -> np.ndarray:
    """Network outputs (normalised translation, log q): A off by (3, 4, 0) m, 0 deg; B off by (0, 0, 5) m, turned 90."""
    t_true = index.positions
    offset = np.array([[3.0, 4, 0], [3, 4, 0], [3, 4, 0], [0, 0, 5], [0, 0, 5]])
    t_pred = (t_true + offset - STATS.t_mean) / STATS.t_std
    yaws = [0.0, 0.0, 0.0, 120.0, 120.0]  # B's truth is 30: 90 degrees off
    w = np.stack([qlog(np.array([np.cos(np.radians(y) / 2), 0, 0, np.sin(np.radians(y) / 2)])) for y in yaws])
    return np.concatenate([t_pred, w], axis=1).astype(np.float32)


def test_metrics_match_hand_computed_answers():
    index = _index()
    poses = FramePoses.from_outputs(_outputs(index), index, STATS)
    np.testing.assert_allclose(poses.t_error_m, [5, 5, 5, 5, 5], atol=1e-3)  # float32 outputs, metres
    np.testing.assert_allclose(poses.r_error_deg, [0, 0, 0, 90, 90], atol=1e-3)
    m = sequence_metrics(poses, index, TRAIN_MEAN)
    a, b = m["sequences"]["seq-a"], m["sequences"]["seq-b"]
    assert a["frames"] == 3 and b["frames"] == 2 and m["overall"]["frames"] == 5
    assert a["median_t_m"] == pytest.approx(5, abs=1e-3) and a["median_r_deg"] == pytest.approx(0, abs=1e-3)
    assert b["mean_r_deg"] == pytest.approx(90, abs=1e-3)
    assert m["overall"]["median_r_deg"] == pytest.approx(0, abs=1e-3)
    assert m["overall"]["mean_r_deg"] == pytest.approx(36, abs=1e-3)  # (0 + 0 + 0 + 90 + 90) / 5
    # the baseline always predicts the *training* mean (1000, -500, 20)
    assert a["baseline_median_t_m"] == pytest.approx(101.0)  # 100, 101, 102 m away
    assert b["baseline_median_t_m"] == pytest.approx((60.0 + np.hypot(60, 6)) / 2)  # median of two
    assert m["overall"]["baseline_median_t_m"] == pytest.approx(100.0)  # of 60, 60.3, 100, 101, 102


def test_predictions_csv_round_trip(tmp_path):
    index = _index()
    poses = FramePoses.from_outputs(_outputs(index), index, STATS)
    path = tmp_path / "p.csv"
    m = index.sequence_index == 1
    part = FramePoses(poses.t_true[m], poses.q_true[m], poses.t_pred[m], poses.q_pred[m])
    write_predictions_csv(path, part, index.sequences[1].frame_ids, "timestamp")
    csv = read_predictions_csv(path)
    np.testing.assert_array_equal(csv["timestamp"], [7, 107])
    np.testing.assert_allclose(np.c_[csv["tx"], csv["ty"], csv["tz"]], index.sequences[1].poses[:, :3, 3])
    np.testing.assert_allclose(csv["tz_pred"] - csv["tz"], [5, 5], atol=1e-3)
    np.testing.assert_allclose(csv["r_error_deg"], [90, 90], atol=1e-3)
    np.testing.assert_allclose(np.c_[csv["qw_pred"], csv["qz_pred"]],
                               [[np.cos(np.radians(60)), np.sin(np.radians(60))]] * 2, atol=1e-6)


def test_table_shows_labels_and_numbers():
    index = _index()
    m = sequence_metrics(FramePoses.from_outputs(_outputs(index), index, STATS), index, TRAIN_MEAN)
    m["sequences"]["seq-b"]["label"] = "LOOP9 (seq-b)"
    table = format_table(m, "title")
    assert "LOOP9 (seq-b)" in table and "5.00 m" in table and "90.00°" in table and "101.00 m" in table


#: How far the bf16 fast path's outputs may move from fp32's, as a share of the largest output, and how much the
#: median position error may change. bf16 keeps 8 significant bits through ResNet34 (the heads run in fp32).
#: Measured on the attention study's AtLoc (seed 0, LOOP1+LOOP2): 2.9% and 0.8% (docs/benchmarks.md).
BF16_OUTPUT_TOLERANCE = 0.05
BF16_MEDIAN_TOLERANCE = 0.03


def test_the_bf16_fast_path_agrees_with_fp32(trained_basic_run):
    """``atloc eval``'s fast path (channels-last, bf16 autocast) against plain fp32 on the same frames."""
    import torch

    from atloc.data.transforms import ImageNormalizer
    from atloc.evaluate import predict
    from atloc.runs import open_run
    from atloc.runs.data import eval_loader

    run = open_run(trained_basic_run)
    index = run.index("test", ["LOOP1", "LOOP2"])
    loader = eval_loader(run.dataset(index, progress=False), 32, 0)
    normalizer = ImageNormalizer(run.stats.image)
    fp32 = predict(run.model, loader, normalizer, "fp32", torch.device("cpu"))
    fast = predict(run.model.to(memory_format=torch.channels_last), loader, normalizer, "bf16", torch.device("cpu"))
    assert np.abs(fast - fp32).max() <= BF16_OUTPUT_TOLERANCE * np.abs(fp32).max()
    assert 0 < np.abs(fast - fp32).max()  # it did run in bf16
    a = np.median(FramePoses.from_outputs(fp32, index, run.stats.pose).t_error_m)
    b = np.median(FramePoses.from_outputs(fast, index, run.stats.pose).t_error_m)
    assert abs(a - b) <= BF16_MEDIAN_TOLERANCE * a


def test_eval_scores_each_pose_on_the_image_the_release_paired_it_with(trained_basic_run, copy_run):
    """``--pairing release``: frame j of the k-th test sequence is predicted from the release's image for it and
    scored against its own pose; ``--ground-truth`` changes only the poses scored against."""
    import json

    from atloc.data.pairing import release_pairing
    from atloc.evaluate import evaluate_run
    from atloc.runs import RunDir, open_run

    run = RunDir(copy_run(trained_basic_run))
    cfg = json.loads(run.config.read_text())
    cfg["precision"] = "fp32"  # the same image gives the same prediction in any batch
    run.config.write_text(json.dumps(cfg))

    def predictions(metrics):
        cols = [read_predictions_csv(run.predictions_csv(Path(s["predictions_file"]).stem)) for s in metrics["sequences"].values()]
        pick = lambda *names: np.concatenate([np.stack([c[n] for n in names], 1) for c in cols])  # noqa: E731
        return pick("tx_pred", "ty_pred", "tz_pred"), pick("tx", "ty", "tz")

    exact = evaluate_run(run.path, workers=0, progress=False)
    assert (exact["ground_truth"], exact["pairing"]) == ("sdk", "exact")
    exact_pred, exact_true = predictions(exact)
    paired = evaluate_run(run.path, workers=0, progress=False, ground_truth="release", pairing="release")
    assert (paired["ground_truth"], paired["pairing"]) == ("release", "release")
    paired_pred, paired_true = predictions(paired)

    index = open_run(run.path, load_model=False).index("test", require_images=False)
    lengths = [len(s) for s in index.sequences]
    assert len(lengths) >= 2 and [m["frames"] for m in paired["sequences"].values()] == lengths
    pairs = release_pairing(lengths)
    image_row = np.concatenate([[0], np.cumsum(lengths)[:-1]])[pairs[:, 0]] + pairs[:, 1]
    np.testing.assert_allclose(paired_pred, exact_pred[image_row], atol=1e-4)  # the paired image's prediction
    assert np.abs(paired_pred - exact_pred).max() > 1e-3  # ... which is not the frame's own
    release_truth = open_run(run.path, load_model=False).index("test", require_images=False,
                                                             ground_truth="release").positions
    np.testing.assert_allclose(paired_true, release_truth, atol=1e-5)  # scored against the frame's own pose
    np.testing.assert_allclose(exact_true, index.positions, atol=1e-5)


def test_atloc_eval_with_its_side_process_writes_what_evaluate_run_writes(trained_basic_run, copy_run):
    """The CLI hands the plots to a side process; the metrics, CSVs and plots are those of ``evaluate_run`` in
    this process, the digest is the checkpoint's (hashed as it was loaded), and the timings add up."""
    import json

    from atloc.cli import main
    from atloc.evaluate import evaluate_run
    from atloc.fileio import file_digest
    from atloc.runs import RunDir

    run = RunDir(copy_run(trained_basic_run))
    here = evaluate_run(run.path, workers=0, progress=False)
    stems = [Path(s["predictions_file"]).stem for s in here["sequences"].values()]
    csvs = {stem: run.predictions_csv(stem).read_bytes() for stem in stems}
    for stem in stems:
        run.trajectory_plot(stem).unlink()
    assert main(["eval", str(run.path), "--workers", "0", "--no-progress"]) == 0
    there = json.loads(run.metrics.read_text())
    assert there["checkpoint_digest"] == here["checkpoint_digest"] == file_digest(there["checkpoint"])
    assert list(there) == list(here)  # the same keys in the same order
    timing = there.pop("seconds")
    here.pop("seconds")
    assert there == here
    assert {stem: run.predictions_csv(stem).read_bytes() for stem in stems} == csvs
    assert all(run.trajectory_plot(stem).read_bytes()[:4] == b"\x89PNG" for stem in stems)
    assert 0 < timing["forward"] <= timing["predict"] <= timing["evaluate_run"]


def test_a_plot_the_side_process_cannot_write_fails_atloc_eval_before_metrics_json(trained_basic_run, copy_run,
                                                                                   capsys):
    from atloc.cli import main
    from atloc.evaluate import evaluate_run
    from atloc.runs import RunDir

    run = RunDir(copy_run(trained_basic_run))
    evaluate_run(run.path, workers=0, progress=False)
    before = run.metrics.read_bytes()
    plots = sorted(run.path.glob("trajectory_*.png"))
    plots[-1].unlink()
    plots[-1].mkdir()  # the rename of the drawn PNG onto it fails
    capsys.readouterr()
    assert main(["eval", str(run.path), "--workers", "0", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and plots[-1].name in err[0], err
    assert run.metrics.read_bytes() == before
