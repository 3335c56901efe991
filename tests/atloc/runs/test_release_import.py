"""``atloc import``: a checkpoint as the release's train.py writes it becomes a run that ``atloc eval`` scores
exactly as the release's eval.py does."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from atloc.cli import main as atloc_main
from atloc.errors import CheckpointError
from atloc.models import build_model
from atloc.runs.release_import import import_release
from tests.helpers import (LOOP1_FOLDER, LOOP2_FOLDER, textured_robotcar_loop, textured_sevenscenes_scene,
                           write_sevenscenes_scene)

#: A 7-Scenes-like scene: 640x480 images, two short test sequences (one image each side of a sequence boundary).
FRAMES = {1: 2, 2: 3, 3: 2}
MEAN, VARIANCE = (0.45, 0.42, 0.40), (0.06, 0.05, 0.07)


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    return textured_sevenscenes_scene(tmp_path_factory.mktemp("seven"), "chess", FRAMES, train=[1], test=[2, 3],
                                      image_seed=3)


def release_checkpoint(path: Path, model: torch.nn.Module, legacy: bool = True, prefix: str = "module.",
                       plus: bool = False, epoch: int = 300) -> Path:
    """The dict the release's train.py saves, in torch 0.4's format: a pickle (protocol 2), not a zip.
    ``epoch_300.pth.tar`` holds ``epoch`` 300: train.py saves it at the top of epoch 300's loop, before training
    it, so after 300 epochs (0 to 299)."""
    state = {prefix + k: v for k, v in model.state_dict().items()}
    criterion = {"sax": torch.tensor([-0.25]), "saq": torch.tensor([-3.5])}
    if plus:
        criterion.update(srx=torch.tensor([0.5]), srq=torch.tensor([-2.5]))
    optim = torch.optim.Adam(model.parameters()).state_dict()
    kwargs = {"_use_new_zipfile_serialization": False, "pickle_protocol": 2} if legacy else {}
    torch.save({"epoch": epoch, "model_state_dict": state, "optim_state_dict": optim,
                "criterion_state_dict": criterion}, path, **kwargs)
    return path


#: The split files of the 7-Scenes stats folders here, as the release writes them (``sequenceN`` lines).
SEVEN_SPLITS = {"train": "sequence1\n", "test": "sequence2\nsequence3\n"}


def stats_dir(path: Path, mean=MEAN, variance=VARIANCE, pose: tuple | None = None,
              splits: dict[str, str] | None = SEVEN_SPLITS) -> Path:
    """A release ``data/<Dataset>/<scene>/`` folder: stats.txt, pose_stats.txt when given, the split files' text."""
    path.mkdir(parents=True, exist_ok=True)
    np.savetxt(path / "stats.txt", np.vstack((mean, variance)), fmt="%8.7f")  # as the release writes them
    if pose is not None:
        np.savetxt(path / "pose_stats.txt", np.vstack(pose), fmt="%8.7f")
    for split, text in (splits or {}).items():
        (path / f"{split}_split.txt").write_text(text)
    return path


@pytest.fixture(scope="module")
def model() -> torch.nn.Module:
    torch.manual_seed(0)
    m = build_model("atloc", pretrained=False)
    with torch.no_grad():  # outputs of order 1 (random-init features are large): metres and a real rotation
        m.fc_xyz.weight.mul_(2e-3)
        m.fc_wpqr.weight.mul_(2e-3)
    return m.eval()


# ---------------------------------------------------------------- the release's eval.py, written out here


def python2_round(x: float) -> int:
    return int(math.floor(x + 0.5))  # x >= 0 here


def release_input(path: Path, mean, variance) -> torch.Tensor:
    """eval.py's data_transform on tools/utils.load_image's PIL image: Resize(256), CenterCrop(256), ToTensor,
    Normalize(stats[0], sqrt(stats[1])), with torchvision 0.2's crop corner under Python 2."""
    from PIL import Image
    from torchvision import transforms

    img = Image.open(path).convert("RGB")
    img = transforms.Resize(256)(img)  # PIL bilinear; the long side int(256 * w / h), as torchvision 0.2
    w, h = img.size
    i, j = python2_round((h - 256) / 2.0), python2_round((w - 256) / 2.0)
    img = img.crop((j, i, j + 256, i + 256))
    x = transforms.ToTensor()(img)
    return transforms.Normalize(mean=list(mean), std=list(np.sqrt(variance)))(x)


def qexp(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return np.hstack((np.cos(n), np.sinc(n / np.pi) * v))


def release_eval(model, image_paths, pose_files, mean, variance, pose_m=(0, 0, 0), pose_s=(1, 1, 1)) -> dict:
    """The inference loop of the release's eval.py (batch 1), its de-normalisation and its two errors."""
    from scipy.spatial.transform import Rotation

    pred_t, pred_q, t_err, r_err = [], [], [], []
    for image, pose_file in zip(image_paths, pose_files):
        with torch.no_grad():
            out = model(release_input(image, mean, variance)[None]).numpy().reshape(-1)
        t = out[:3] * np.asarray(pose_s) + np.asarray(pose_m)
        q = qexp(out[3:])
        T = np.loadtxt(pose_file)
        xyzw = Rotation.from_matrix(T[:3, :3]).as_quat()
        q_true = np.r_[xyzw[3], xyzw[:3]]
        q_true *= np.sign(q_true[0])  # process_poses: q *= sign(q[0])
        d = min(1.0, max(-1.0, abs(float(np.dot(q, q_true)))))
        pred_t.append(t)
        pred_q.append(q)
        t_err.append(np.linalg.norm(t - T[:3, 3]))
        r_err.append(2 * np.arccos(d) * 180 / np.pi)
    return {"t": np.array(pred_t), "q": np.array(pred_q), "t_err": np.array(t_err), "r_err": np.array(r_err)}


# ---------------------------------------------------------------- tests


@pytest.fixture(scope="module")
def release_files(model, tmp_path_factory) -> tuple[Path, Path]:
    """A checkpoint as the release wrote it (torch 0.4's pickle, DataParallel's prefix) and its stats folder."""
    folder = tmp_path_factory.mktemp("release")
    return release_checkpoint(folder / "epoch_300.pth.tar", model), stats_dir(folder / "stats")


@pytest.fixture(scope="module")
def imported(scene, release_files, tmp_path_factory) -> tuple[Path, str]:
    """``atloc import`` of ``release_files`` through the command line, and what it printed."""
    import contextlib
    import io

    ck, stats = release_files
    run = tmp_path_factory.mktemp("imported") / "run"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = atloc_main(["import", str(ck), "--dataset", "7scenes", "--root", str(scene), "--scene", "chess",
                           "--out", str(run), "--stats", str(stats)])
    assert code == 0
    return run, printed.getvalue()


def test_eval_of_an_imported_checkpoint_equals_the_release_eval_loop(scene, model, imported):
    from atloc.runs.predictions import read_predictions_csv

    run, printed = imported
    assert "sax -0.2500" in printed and "saq -3.5000" in printed  # the learned loss weights are shown
    assert "(epoch 300)" in printed and "test split: seq-02, seq-03" in printed
    assert atloc_main(["eval", str(run), "--no-progress", "--workers", "0"]) == 0
    metrics = json.loads((run / "metrics.json").read_text())
    # epoch_300 is the model after 300 epochs: epoch 300, as a run trained here for 300 epochs calls its last
    assert metrics["checkpoint_epoch"] == 300
    assert list(metrics["sequences"]) == ["seq-02", "seq-03"]  # the --stats folder's test_split.txt

    for seq in ("seq-02", "seq-03"):
        folder = scene / "chess" / seq
        images = sorted(folder.glob("*.color.png"))
        ref = release_eval(model, images, [p.with_name(p.name.replace(".color.png", ".pose.txt")) for p in images],
                           MEAN, VARIANCE)
        ours = read_predictions_csv(run / "predictions" / f"{seq}.csv")
        got_t = np.stack([ours[f"t{a}_pred"] for a in "xyz"], 1)
        got_q = np.stack([ours[f"q{a}_pred"] for a in "wxyz"], 1)
        np.testing.assert_allclose(got_t, ref["t"], atol=1e-5)
        sign = np.sign((got_q * ref["q"]).sum(1, keepdims=True))  # a quaternion and its negative are one rotation
        np.testing.assert_allclose(got_q * sign, ref["q"], atol=1e-5)
        np.testing.assert_allclose(ours["t_error_m"], ref["t_err"], atol=1e-5)
        # the angle to 1e-5 radians (quaternions agreeing to 1e-5 allow about that much)
        np.testing.assert_allclose(np.radians(ours["r_error_deg"]), np.radians(ref["r_err"]), atol=1e-5)


def test_the_release_preprocessing_is_what_makes_the_numbers_agree(scene, model):
    """The control of the test above: this project's own resize and crop give other predictions, so agreeing
    to 1e-5 is the release's geometry, not a network that ignores its input."""
    from atloc.data.image_store import resize_short_side
    from atloc.data.release import release_centre_origin, release_resize
    from atloc.data.sevenscenes import load_image
    from atloc.data.transforms import crop_origin

    path = sorted((scene / "chess" / "seq-02").glob("*.color.png"))[0]
    rgb = load_image(path)
    theirs = release_resize(rgb, 256)
    top, left = release_centre_origin(*theirs.shape[:2], 256)
    assert (theirs.shape, top, left) == ((256, 341, 3), 0, 43)  # 85 px margin: Python 2 rounds 42.5 up
    assert crop_origin(256, 341, 256, train=False) == (0, 42)
    assert crop_origin(256, 341, 256, train=False, preprocess="release") == (0, 43)
    ours = resize_short_side(rgb, 256)
    mean = torch.tensor(MEAN)[:, None, None]
    std = torch.tensor(np.sqrt(VARIANCE), dtype=torch.float32)[:, None, None]

    def crop(img, r, c):
        return (torch.from_numpy(img[r:r + 256, c:c + 256].astype(np.float32) / 255).permute(2, 0, 1) - mean) / std

    batch = torch.stack([release_input(path, MEAN, VARIANCE), crop(theirs, top, left), crop(theirs, 0, 42),
                         crop(ours, 0, 43)])
    with torch.no_grad():
        ref, same, floor_crop, area_resize = model(batch).numpy()
    np.testing.assert_allclose(same, ref, atol=1e-5)
    assert np.abs(floor_crop - ref).max() > 1e-4  # the floor-centred crop
    assert np.abs(area_resize - ref).max() > 1e-4  # OpenCV's area resize


def test_import_writes_a_run_the_workbench_opens(model, imported):
    from atloc.runs import open_run

    run = open_run(imported[0])
    assert run.model_name == "atloc" and run.epoch == 299  # 0-based, the last epoch trained (of 300)
    assert run.config.data.preprocess == "release" and (run.config.data.resize, run.config.data.crop_size) == (256, 256)
    assert run.config.dropout == 0.0  # F.dropout without training= in the release: a no-op under torch 0.4.1
    np.testing.assert_allclose(run.stats.image.std, np.sqrt(VARIANCE))
    for k, v in model.state_dict().items():
        torch.testing.assert_close(run.model.state_dict()[k], v)
    provenance = json.loads((run.dir.path / "import.json").read_text())
    assert provenance["protocol"] == "release" and provenance["loss_weights"] == {"sax": -0.25, "saq": -3.5}
    assert provenance["epoch"] == 300 and run.config.optim.epochs == 300
    assert provenance["splits"]["train"] == ["seq-01"] and provenance["splits"]["test"] == ["seq-02", "seq-03"]
    assert sorted(p.name for p in run.dir.path.parent.iterdir()) == ["run"]  # no temporary left beside it


@pytest.mark.parametrize("name, plus, legacy", [("atloc-plus", True, True), ("atloc-lstm", False, True),
                                                ("atloc-basic", False, False)])
def test_the_variant_is_inferred_from_the_keys(scene, tmp_path, name, plus, legacy):
    torch.manual_seed(1)
    built = build_model(name, pretrained=False)
    ck = release_checkpoint(tmp_path / "ck.pth.tar", built, legacy=legacy, prefix="module." if legacy else "",
                            plus=plus)
    done = import_release(ck, "7scenes", scene, "chess", tmp_path / "run", stats=stats_dir(tmp_path / "stats"))
    assert done.model == name
    assert set(done.loss_weights) == ({"sax", "saq", "srx", "srq"} if plus else {"sax", "saq"})
    saved = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)["model_state_dict"]
    assert saved.keys() == built.state_dict().keys()  # the prefix is gone, every weight is there
    notes = " ".join(json.loads((tmp_path / "run" / "import.json").read_text())["notes"])
    assert ("torch.randn" in notes) == (name == "atloc-lstm")  # the LSTM's random initial states are not ours


@pytest.mark.parametrize("expected", [None, "atloc-plus", "atloc-lstm"])
def test_an_atloc_plus_around_the_lstm_loads_as_the_network_it_wraps(scene, tmp_path, expected):
    """``--model AtLocPlus --lstm True``: the release's AtLocPlus holds an LSTM AtLoc under ``atlocplus.``. At
    test time AtLoc+ predicts each frame with that network, so the import loads it as ``atloc-lstm``."""
    from atloc.runs import open_run

    torch.manual_seed(2)
    lstm = build_model("atloc-lstm", pretrained=False).eval()
    ck = release_checkpoint(tmp_path / "ck.pth.tar", lstm, prefix="module.atlocplus.", plus=True)
    done = import_release(ck, "7scenes", scene, "chess", tmp_path / "run", stats=stats_dir(tmp_path / "stats"),
                          model=expected)
    assert done.model == "atloc-lstm" and set(done.loss_weights) == {"sax", "saq", "srx", "srq"}
    run = open_run(done.run)
    assert run.model_name == "atloc-lstm"
    for k, v in lstm.state_dict().items():
        torch.testing.assert_close(run.model.state_dict()[k], v)
    x = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(run.model(x), lstm(x))
    provenance = json.loads((done.run / "import.json").read_text())
    assert provenance["trained_as"] == "atloc-plus" and provenance["model"] == "atloc-lstm"
    with pytest.raises(CheckpointError, match="holds a 'atloc-lstm' model \\(trained inside atloc-plus\\), not 'atloc'"):
        import_release(ck, "7scenes", scene, "chess", tmp_path / "run2", stats=tmp_path / "stats", model="atloc")


def test_robotcar_takes_the_translation_statistics_of_pose_stats(tmp_path, release_files):
    from atloc.runs import open_run
    from tests.helpers import write_robotcar_scene

    root = tmp_path / "rc"
    write_robotcar_scene(root, "loop", images=False)
    pose = ((5736292.5, 620253.0, 110.5), (110.9, 98.5, 1.38))
    splits = {"train": "2014-06-26-08-53-56\n", "test": "2014-06-26-09-24-58\n"}
    done = import_release(release_files[0], "robotcar", root, "loop", tmp_path / "run",
                          stats=stats_dir(tmp_path / "stats", pose=pose, splits=splits))
    run = open_run(done.run, load_model=False)
    np.testing.assert_allclose(run.stats.pose.t_mean, pose[0])
    np.testing.assert_allclose(run.stats.pose.t_std, pose[1])
    np.testing.assert_allclose(run.stats.train_mean_m, pose[0])
    assert run.config.data.ground_truth == "release"


def test_recorded_statistics_and_splits_are_the_release_files(release_files, tmp_path):
    """Without --stats the release's own files of the scene: chess's stats.txt (its numbers as the file writes
    them) and split files (train sequences 1, 2, 4, 6; test 3, 5), whose training poses give the baseline."""
    from atloc.data.release import RECORDED
    from atloc.runs import open_run

    poses = write_sevenscenes_scene(tmp_path / "seven", "chess", frames={n: 2 for n in range(1, 7)}, train=[1],
                                    test=[2], images=False)  # the scene's own split files say otherwise
    done = import_release(release_files[0], "7scenes", tmp_path / "seven", "chess", tmp_path / "run")
    stats = json.loads((done.run / "stats.json").read_text())
    variance = (4.329720281018845096e-02, 5.278270383679337097e-02, 4.760929057962018374e-02)  # the release's file
    assert RECORDED[("7scenes", "chess")].image_variance == variance
    np.testing.assert_allclose(stats["image"]["std"], np.sqrt(variance), rtol=1e-15)
    assert stats["image"]["mean"] == [5.009650708326967017e-01, 4.413125411911532625e-01, 4.458285283490354689e-01]
    assert done.image_stats_source.startswith("BingCS/AtLoc@1f540b6ac3a0c36b1afa6f5cc17536aa68c56178 data/7Scenes")
    provenance = json.loads((done.run / "import.json").read_text())
    assert provenance["splits"]["train"] == ["seq-01", "seq-02", "seq-04", "seq-06"]
    assert provenance["splits"]["test"] == ["seq-03", "seq-05"] and done.test_split == ["seq-03", "seq-05"]
    train = np.concatenate([poses[f"seq-0{n}"][:, :3, 3] for n in (1, 2, 4, 6)])
    np.testing.assert_allclose(open_run(done.run, load_model=False).stats.train_mean_m, train.mean(0))


@pytest.mark.parametrize("case, expected", [
    ("not-release", "no 'model_state_dict'"),
    ("stats-shape", "holds 3x3 numbers"),
    ("stats-text", "not a release statistics file"),
    ("wrong-model", "holds a 'atloc' model, not 'atloc-lstm'"),
    ("no-stats", "no recorded release statistics"),
    ("out-exists", "exists and is not empty"),
    ("no-sequence", "cannot read the release's test split (seq-02, seq-03) there"),
    ("one-split-file", "holds train_split.txt but not test_split.txt"),
])
def test_bad_inputs_are_one_line_and_write_nothing(scene, release_files, tmp_path, capsys, case, expected):
    ck = release_files[0]
    stats = stats_dir(tmp_path / "stats")
    out = tmp_path / "run"
    args = ["import", str(ck), "--dataset", "7scenes", "--root", str(scene), "--scene", "chess", "--out", str(out),
            "--stats", str(stats)]
    if case == "not-release":
        torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
        args[1] = str(tmp_path / "other.pt")
    elif case == "stats-shape":
        np.savetxt(stats / "stats.txt", np.ones((3, 3)))
    elif case == "stats-text":
        (stats / "stats.txt").write_text("mean std\n1 2\n")
    elif case == "wrong-model":
        args += ["--model", "atloc-lstm"]
    elif case == "no-stats":
        (scene / "kitchen").mkdir(exist_ok=True)
        args = [a if a != "chess" else "kitchen" for a in args[:-2]]
    elif case == "out-exists":
        out.mkdir()
        (out / "config.json").write_text("{}")
    elif case == "no-sequence":  # a scene folder of the dataset's name that holds none of its sequences
        (tmp_path / "empty" / "chess").mkdir(parents=True)
        args[args.index("--root") + 1] = str(tmp_path / "empty")
    elif case == "one-split-file":
        (stats / "test_split.txt").unlink()
    before = sorted(p.name for p in tmp_path.iterdir())
    assert atloc_main(args) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    if case == "out-exists":
        assert (out / "config.json").read_text() == "{}"


def test_an_imported_robotcar_run_is_scored_with_the_release_protocol(tmp_path, release_files, capsys):
    """By default an imported run is scored as the release scored it: its ground truth, its pairing and its own
    test split. The release's loop test_split.txt lists LOOP2 alone (LOOP1 and two 2014-05-14 lines start with
    #), so LOOP2 is the split's first sequence: pose j is scored on the image of frame j - 1 (pose 0 on its own
    first image), whatever the scene's own split file says (LOOP1 then LOOP2 here, which would put LOOP2 two
    frames behind and its first pose on LOOP1's last image). ``--pairing release-processed`` scores it on the
    images as process_robotcar.py stored them, frame j - 2; ``--protocol own`` pairs each pose with its own
    image over the scene's split. Each frame has its own image here, so the predictions show the shifts."""
    from atloc.runs.predictions import read_predictions_csv

    root = tmp_path / "rc"
    loop1, loop2 = LOOP1_FOLDER, LOOP2_FOLDER
    textured_robotcar_loop(root, train=[loop1], test=[loop1, loop2], image_seed=5)
    done = import_release(release_files[0], "robotcar", root, "loop", tmp_path / "run")  # the recorded files
    provenance = json.loads((done.run / "import.json").read_text())
    assert provenance["splits"]["test"] == [loop2]
    assert provenance["splits"]["train"] == ["2014-06-26-09-24-58", "2014-06-26-08-53-56"]
    assert any("not undistorted" in n for n in provenance["notes"])  # imported without --camera-models

    preds = {}
    for label, extra in (("release", []), ("processed", ["--pairing", "release-processed"]),
                         ("own", ["--protocol", "own"])):
        assert atloc_main(["eval", str(done.run), "--no-progress", "--workers", "0", *extra]) == 0
        printed = capsys.readouterr().out
        metrics = json.loads((done.run / "metrics.json").read_text())
        assert metrics["ground_truth"] == "release"
        if label == "own":
            assert metrics["protocol"] == "own" and metrics["pairing"] == "exact"
            assert list(metrics["sequences"]) == [loop1, loop2] and metrics["unlike_release"] == []
        else:
            assert metrics["protocol"] == "release" and list(metrics["sequences"]) == [loop2]
            assert metrics["pairing"] == ("release" if label == "release" else "release-processed")
            line = printed.splitlines()[0]
            assert line.startswith("protocol release: differs from this project's own protocol in ground truth "
                                   "release (own: sdk), pairing " + metrics["pairing"] + " (own: exact), "
                                   "test-time preprocessing release (own: atloc); unlike the release: images "
                                   "not undistorted (no --camera-models)"), line
            assert f"test split: {loop2} (BingCS/AtLoc@1f540b6" in printed
        preds[label] = read_predictions_csv(done.run / "predictions" / f"LOOP2_{loop2}.csv")
    own = np.stack([preds["own"][f"t{a}_pred"] for a in "xyz"], 1)
    shifted = np.stack([preds["release"][f"t{a}_pred"] for a in "xyz"], 1)
    twice = np.stack([preds["processed"][f"t{a}_pred"] for a in "xyz"], 1)
    np.testing.assert_allclose(shifted[1:], own[:-1], atol=1e-5)  # pose j on image j - 1
    np.testing.assert_allclose(shifted[0], own[0], atol=1e-5)  # pose 0 on the list's inserted first image
    np.testing.assert_allclose(twice[2:], own[:-2], atol=1e-5)  # pose j on the file holding image j - 2
    np.testing.assert_allclose(twice[:2], own[[0, 0]], atol=1e-5)
    assert np.abs(shifted[1:] - own[1:]).max() > 1e-4 and np.abs(twice[2:] - shifted[2:]).max() > 1e-4
    for label in ("release", "processed"):  # the same poses scored
        np.testing.assert_array_equal(preds[label]["tx"], preds["own"]["tx"])


def test_an_imported_run_opens_in_the_analyses_the_views_and_the_app(imported, tmp_path, monkeypatch):
    """The imported run is a run like any other: every analysis, both 3D views and the app open it."""
    from tests.helpers import app_on_runs, viser_opens

    run = imported[0]
    if not (run / "metrics.json").is_file():
        assert atloc_main(["eval", str(run), "--no-progress", "--workers", "0"]) == 0
    r = str(run)
    for words in (["saliency", "--run", r, "--seq", "seq-02", "--frames", "0", "1", "--no-video", "--pngs", "1"],
                  ["saliency", "--run", r, "--seq", "seq-02", "--frames", "0", "--method", "release", "--no-video"],
                  ["attention", "--run", r, "--seq", "seq-02", "--no-progress"],
                  ["feature-distance", "--run", r, "--seq", "seq-02", "--no-progress"],
                  ["neighbours", "--run", r, "--seq", "seq-02", "--frame", "1", "--k", "1", "--no-progress"],
                  ["retrieval", "--run", r, "--seq", "seq-02", "seq-03", "--k", "1", "--no-progress"],
                  ["robustness", "--run", r, "--seq", "seq-02", "seq-03", "--no-progress"]):
        assert atloc_main(["explain", *words]) == 0, words

    from views import rerun_view

    rerun_view.main(run=run, seq=["seq-02"], save=tmp_path / "rec.rrd")
    assert (tmp_path / "rec.rrd").stat().st_size > 0
    viser_opens([run], "seq-02")
    at = app_on_runs({"release-chess": run}, tmp_path / "runs", monkeypatch, timeout=180)
    assert not at.exception, [e.value for e in at.exception]
    assert not at.error, [e.value for e in at.error]
    assert "release-chess" in " ".join(str(m.value) for m in at.markdown) + " ".join(
        str(getattr(d, "value", "")) for d in at.dataframe) or any("release-chess" in str(s.options)
                                                                   for s in at.selectbox)
