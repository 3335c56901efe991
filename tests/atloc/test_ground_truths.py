"""``atloc eval --ground-truth`` on a 7-Scenes run: a pseudo ground truth in the run's frame, one in another
(refused, or scored after the similarity), several side by side, a run trained on a pseudo ground truth, bad
flags and bad lines (exit 2, one line, nothing written before lost)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import atloc.cli
from atloc.runs.predictions import read_predictions_csv
from atloc.ground_truths import format_side_by_side
from atloc.runs.config import TrainConfig

from tests.helpers import link_copy, write_pseudo_gt, write_sevenscenes_scene

SIMILARITY = (2.0, Rotation.from_euler("zyx", [40, 10, -5], degrees=True).as_matrix(), np.array([1.0, -2.0, 3.0]))


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny 7-Scenes scene (train seq-01, seq-02; test seq-03, seq-04), its dslam-like pseudo ground truth (its
    poses) and sfm-like one (``SIMILARITY``), and an atloc-basic run of one epoch trained on the dataset's poses."""
    from atloc.train.loop import train

    root = tmp_path_factory.mktemp("pgt-world")
    poses = write_sevenscenes_scene(root / "data", "chess", frames={1: 8, 2: 8, 3: 5, 4: 4}, train=[1, 2],
                                    test=[3, 4])
    splits = {"train": {k: poses[k] for k in ("seq-01", "seq-02")},
              "test": {k: poses[k] for k in ("seq-03", "seq-04")}}
    dslam = write_pseudo_gt(root / "pgt/dslam/7scenes", "chess", splits)
    sfm = write_pseudo_gt(root / "pgt/sfm/7scenes", "chess", splits, focal=526.22, similarity=SIMILARITY)
    cfg = TrainConfig(out=root / "run", model="atloc-basic", pretrained="off", progress=False)
    cfg.data.dataset, cfg.data.root, cfg.data.scene = "7scenes", root / "data", "chess"
    cfg.data.resize, cfg.data.crop_size, cfg.data.workers, cfg.data.cache_dir = 48, 32, 0, root / "cache"
    cfg.data.val_fraction = 0.0
    cfg.optim.epochs, cfg.optim.batch_size = 1, 8
    train(cfg)
    return {"root": root, "data": root / "data", "dslam": dslam, "sfm": sfm, "run": root / "run", "poses": poses}


def _eval(capsys, run, *flags):
    rc = atloc.cli.main(["eval", str(run), "--no-progress", *flags])
    out, err = capsys.readouterr()
    return rc, out, err


def _metrics(run):
    return json.loads((run / "metrics.json").read_text())


def test_a_pseudo_ground_truth_in_the_runs_frame_scores_as_the_datasets_poses(world, tmp_path, capsys):
    run = link_copy(world["run"], tmp_path / "run")
    rc, out, err = _eval(capsys, run)
    assert rc == 0, err
    own = _metrics(run)
    assert own["ground_truth"] == "dataset" and list(own["ground_truths"]) == ["dataset"]
    assert own["ground_truths"]["dataset"]["frame_fit"] is None and own["frames_left_out"] == 0
    assert "under each ground truth" not in out  # nothing compared: no side-by-side table
    rc, out, err = _eval(capsys, run, "--ground-truth", "dslam", "--pseudo-gt", str(world["dslam"]))
    assert rc == 0, err
    m = _metrics(run)
    assert m["ground_truth"] == "dslam" and m["pseudo_gt"] == str(world["dslam"])
    fit = m["ground_truths"]["dslam"]["frame_fit"]
    assert fit["same_frame"] and fit["source"] == "dataset" and fit["frames"] == 16
    assert not m["ground_truths"]["dslam"]["aligned"]
    for name in ("seq-03", "seq-04"):  # the same poses: the same errors (the pose files round to 8 digits)
        for key in ("median_t_m", "mean_t_m", "median_r_deg", "baseline_median_t_m"):
            assert m["sequences"][name][key] == pytest.approx(own["sequences"][name][key], abs=1e-5)
    assert "ground truth dslam" in out and "dslam vs the run's dataset: the same frame" in out
    assert "scored as predicted" in out


def test_a_pseudo_ground_truth_in_another_frame_is_refused_and_nothing_is_lost(world, tmp_path, capsys):
    run = link_copy(world["run"], tmp_path / "run")
    assert _eval(capsys, run)[0] == 0
    before = {p: p.read_bytes() for p in [run / "metrics.json", *sorted((run / "predictions").iterdir())]}
    rc, out, err = _eval(capsys, run, "--ground-truth", "sfm", "--pseudo-gt", str(world["sfm"]))
    assert rc == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert ("--ground-truth sfm: its poses are in another frame than the dataset poses the run trained on "
            "(scale 2.000, rotation") in err and "--align similarity" in err
    assert {p: p.read_bytes() for p in before} == before


def test_two_ground_truths_side_by_side_after_the_similarity(world, tmp_path, capsys):
    run = link_copy(world["run"], tmp_path / "run")
    rc, out, err = _eval(capsys, run, "--ground-truth", "dslam", "sfm", "--pseudo-gt", str(world["dslam"]),
                         str(world["sfm"]), "--align", "similarity")
    assert rc == 0, err
    m = _metrics(run)
    assert list(m["ground_truths"]) == ["dslam", "sfm"] and m["ground_truth"] == "dslam"
    d, s = m["ground_truths"]["dslam"], m["ground_truths"]["sfm"]
    assert d["aligned"] and s["aligned"] and not s["frame_fit"]["same_frame"]
    assert s["frame_fit"]["scale"] == pytest.approx(2.0, abs=1e-6) and s["pseudo_gt"] == str(world["sfm"])
    # the CSVs hold the first ground truth's frames: the errors under sfm, by hand from them, are the position
    # errors doubled (|s R p + t - (s R g + t)| = s |p - g|) and the rotation errors as they are
    for name in ("seq-03", "seq-04"):
        csv = read_predictions_csv(run / "predictions" / f"{name}.csv")
        t_err = np.linalg.norm(np.stack([csv[f"t{a}_pred"] - csv[f"t{a}"] for a in "xyz"], 1), axis=1)
        assert d["sequences"][name]["median_t_m"] == pytest.approx(np.median(t_err), abs=2e-6)
        assert s["sequences"][name]["median_t_m"] == pytest.approx(2 * np.median(t_err), abs=1e-5)
        assert s["sequences"][name]["median_r_deg"] == pytest.approx(np.median(csv["r_error_deg"]), abs=1e-3)
        assert s["sequences"][name]["frames"] == d["sequences"][name]["frames"] == len(t_err)
    assert s["overall"]["median_t_m"] == pytest.approx(2 * d["overall"]["median_t_m"], abs=1e-5)
    # the training mean moves with the predictions: the baseline doubles too
    assert s["overall"]["baseline_median_t_m"] == pytest.approx(2 * d["overall"]["baseline_median_t_m"], abs=1e-5)
    table = out[out.index("median position / rotation error under each ground truth"):]
    assert table == format_side_by_side(m) + "\n"
    lines = table.splitlines()
    assert lines[0] == "median position / rotation error under each ground truth, on the 9 frames all list"
    assert lines[1].split() == ["sequence", "dslam", "sfm"]
    overall = next(line for line in lines if line.startswith("overall")).split()
    assert float(overall[4]) == pytest.approx(2 * float(overall[1]), abs=2e-3) and overall[3] == overall[6]
    assert "sfm vs the run's dataset: another frame (scale 2.0000" in table and "--align similarity" in table


def test_frames_one_ground_truth_lacks_are_left_out_of_all(world, tmp_path, capsys):
    run = link_copy(world["run"], tmp_path / "run")
    sfm = shutil.copytree(world["sfm"], tmp_path / "sfm")
    test_file = sfm / "chess_test.txt"
    test_file.write_text("".join(line + "\n" for line in test_file.read_text().splitlines()
                                 if not line.startswith("seq-04/frame-000002")))
    rc, out, err = _eval(capsys, run, "--ground-truth", "dataset", "sfm", "--pseudo-gt", str(sfm), "--align",
                         "similarity")
    assert rc == 0, err
    m = _metrics(run)
    assert m["frames_left_out"] == 1 and m["overall"]["frames"] == 8
    assert m["ground_truths"]["dataset"]["sequences"]["seq-04"]["frames"] == 3
    assert m["ground_truths"]["sfm"]["sequences"]["seq-04"]["frames"] == 3
    assert read_predictions_csv(run / "predictions" / "seq-04.csv")["frame"].tolist() == [0, 1, 3]
    assert m["ground_truths"]["dataset"]["frame_fit"] is None  # the run's own: nothing to compare
    assert "on the 8 frames all list (1 left out: not in every ground truth)" in out


def test_a_run_trained_on_a_pseudo_ground_truth(world, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(world["root"])  # --pseudo-gt relative: config.json records it absolute
    out_dir = tmp_path / "sfm-run"
    rc = atloc.cli.main(["train", "--dataset", "7scenes", "--root", "data", "--scene", "chess", "--out", str(out_dir),
                         "--model", "atloc-basic", "--epochs", "1", "--batch-size", "8", "--resize", "48",
                         "--crop-size", "32", "--pretrained", "off", "--workers", "0", "--val-fraction", "0",
                         "--cache-dir", str(world["root"] / "cache"), "--no-progress",
                         "--ground-truth", "sfm", "--pseudo-gt", "pgt/sfm/7scenes"])
    capsys.readouterr()
    assert rc == 0
    data = json.loads((out_dir / "config.json").read_text())["data"]
    assert data["ground_truth"] == "sfm" and data["pseudo_gt"] == str(world["sfm"])
    stats = json.loads((out_dir / "stats.json").read_text())
    s, R, t = SIMILARITY  # trained on the sfm poses: the training mean is theirs
    train_centres = np.concatenate([world["poses"][k][:, :3, 3] for k in ("seq-01", "seq-02")])
    np.testing.assert_allclose(stats["train_mean_m"], (s * train_centres @ R.T + t).mean(0), atol=1e-6)
    rc, out, err = _eval(capsys, out_dir)
    assert rc == 0, err
    assert _metrics(out_dir)["ground_truth"] == "sfm" and "ground truth sfm" in out
    csv = read_predictions_csv(out_dir / "predictions" / "seq-03.csv")
    sfm_centres = s * world["poses"]["seq-03"][:, :3, 3] @ R.T + t
    np.testing.assert_allclose(np.stack([csv["tx"], csv["ty"], csv["tz"]], 1), sfm_centres, atol=1e-5)
    rc, out, err = _eval(capsys, out_dir, "--ground-truth", "dataset")
    assert rc == 2 and "another frame than the sfm poses the run trained on (scale 0.500" in err
    moved = shutil.move(str(world["sfm"]), str(tmp_path / "moved-sfm"))
    try:
        rc, out, err = _eval(capsys, out_dir)
        assert rc == 2 and err.count("\n") == 1 and "pseudo ground truth folder not found" in err
        rc, out, err = _eval(capsys, out_dir, "--pseudo-gt", moved)  # the run's own ground truth, moved
        assert rc == 0, err
        assert _metrics(out_dir)["pseudo_gt"] == moved
    finally:
        shutil.move(moved, str(world["sfm"]))


@pytest.mark.parametrize("flags, message", [
    (["--ground-truth", "sdk"], "--ground-truth sdk: not a ground truth of --dataset 7scenes (its ground truths: "
                                "dataset, dslam, sfm)"),
    (["--ground-truth", "sfm"], "--ground-truth sfm needs --pseudo-gt DIR"),
    (["--ground-truth", "dslam", "dslam", "--pseudo-gt", "{dslam}", "{dslam}"], "--ground-truth dslam: named twice"),
    (["--ground-truth", "dslam", "sfm", "--pseudo-gt", "{dslam}"],
     "--pseudo-gt: give one folder per pseudo ground truth named (dslam sfm: 2), got 1"),
    (["--ground-truth", "dataset", "--pseudo-gt", "{dslam}"],
     "--pseudo-gt: give one folder per pseudo ground truth named (none: 0), got 1"),
    (["--ground-truth", "dslam", "--pseudo-gt", "{bad}"], "{bad}/chess_test.txt:2: expected 9 fields"),
])
def test_bad_flags_and_bad_lines_exit_2_in_one_line(world, tmp_path, capsys, flags, message):
    run = link_copy(world["run"], tmp_path / "run")
    bad = shutil.copytree(world["dslam"], tmp_path / "bad")
    lines = (bad / "chess_test.txt").read_text().splitlines()
    lines[1] = " ".join(lines[1].split()[:-1])  # the focal length missing
    (bad / "chess_test.txt").write_text("\n".join(lines) + "\n")
    paths = {"dslam": str(world["dslam"]), "bad": str(bad)}
    rc, out, err = _eval(capsys, run, *[f.format(**paths) for f in flags])
    assert rc == 2 and out == "" and err.count("\n") == 1 and message.format(**paths) in err
    assert not (run / "metrics.json").exists()


def test_the_train_flags_check_the_ground_truth_before_anything_is_written(world, tmp_path, capsys):
    base = ["train", "--dataset", "7scenes", "--root", str(world["data"]), "--scene", "chess", "--out",
            str(tmp_path / "run"), "--pretrained", "off", "--no-progress"]
    for flags, message in ((["--ground-truth", "release"], "--ground-truth release: not a ground truth of --dataset "
                                                           "7scenes"),
                           (["--ground-truth", "dslam"], "--ground-truth dslam needs --pseudo-gt DIR"),
                           (["--pseudo-gt", str(world["dslam"])], "applies to --ground-truth dslam or sfm")):
        rc = atloc.cli.main(base + flags)
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and message in err
        assert not (tmp_path / "run").exists()
    rc = atloc.cli.main(["train", "--dataset", "robotcar", "--root", str(world["data"]), "--ground-truth", "sfm",
                         "--out", str(tmp_path / "run")])
    assert rc == 2 and "not a ground truth of --dataset robotcar (its ground truths: sdk, sdk-good, release)" \
        in capsys.readouterr().err


def test_older_configs_wrote_the_robotcar_default_for_every_run(world, tmp_path):
    cfg = json.loads((world["run"] / "config.json").read_text())
    assert cfg["schema"] == 4 and cfg["data"]["ground_truth"] is None and cfg["data"]["pseudo_gt"] is None
    older = dict(cfg, schema=3, data={k: v for k, v in cfg["data"].items() if k != "pseudo_gt"})
    older["data"]["ground_truth"] = "sdk"  # what schema 3 wrote for a 7-Scenes run: not a 7-Scenes ground truth
    read = TrainConfig.from_dict(older)
    assert read.data.ground_truth is None and read.validate() is read
    kept = TrainConfig.from_dict(dict(older, data=dict(older["data"], dataset="robotcar", ground_truth="release")))
    assert kept.data.ground_truth == "release"
    now = TrainConfig.from_dict(dict(cfg, data=dict(cfg["data"], ground_truth="sdk")))  # schema 4: as written
    assert now.data.ground_truth == "sdk"
