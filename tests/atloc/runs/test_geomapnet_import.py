"""``atloc import --model posenet|mapnet``: a checkpoint as geomapnet's trainer writes it becomes a run that
``atloc eval`` scores as geomapnet's eval.py does (the whole resized image, no crop).

The networks here are built as geomapnet's models/posenet.py builds them (torchvision's ResNet34, its
``avgpool`` and ``fc`` replaced), not with this project's code, and saved as its common/train.py saves them;
eval.py's loop is written out below (its transform, loaders, ``qexp``, un-normalisation and two errors)."""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn
from torch.nn import functional as F

from atloc.cli import main as atloc_main
from tests.helpers import LOOP1_FOLDER, LOOP2_FOLDER, textured, textured_robotcar_loop, textured_sevenscenes_scene

#: Two test sequences of two frames (the tuples of MapNet cross their boundary, as geomapnet's MF does).
FRAMES = {1: 2, 2: 2, 3: 2}
MEAN, VARIANCE = (0.45, 0.42, 0.40), (0.06, 0.05, 0.07)
#: A pose_stats.txt that normalises (7-Scenes' hold 0 and 1): the un-normalisation is exercised.
POSE_MEAN, POSE_STD = (0.3, -0.2, 1.1), (0.5, 2.0, 0.8)
#: eval.py with configs/mapnet.ini: MF tuples of 3 frames, 10 apart.
STEPS, SKIP = 3, 10
#: The spread of the test networks' outputs over images (normalised units; ``their_network``).
SPREAD = 0.05


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    return textured_sevenscenes_scene(tmp_path_factory.mktemp("seven"), "chess", FRAMES, train=[1], test=[2, 3],
                                      pose_seed=4, image_seed=7)


@pytest.fixture(scope="module")
def posenet() -> nn.Module:
    """One random-weight geomapnet PoseNet for the tests of keys and inputs."""
    return their_network(mapnet=False, seed=5)


@pytest.fixture(scope="module")
def stats(tmp_path_factory) -> Path:
    """geomapnet's data/7Scenes/chess/ folder: stats.txt (mean; variance) and pose_stats.txt (mean; std)."""
    folder = tmp_path_factory.mktemp("geomapnet") / "chess"
    folder.mkdir()
    np.savetxt(folder / "stats.txt", np.vstack((MEAN, VARIANCE)))
    np.savetxt(folder / "pose_stats.txt", np.vstack((POSE_MEAN, POSE_STD)), fmt="%8.7f")
    return folder


# ---------------------------------------------------------------- geomapnet's networks and its eval.py, written out


class TheirPoseNet(nn.Module):
    """models/posenet.py's PoseNet around ``torchvision.models.resnet34``: avgpool -> AdaptiveAvgPool2d(1),
    fc -> Linear(512, 2048), ReLU, dropout (``F.dropout(x, p)`` without ``training=``: a no-op in torch 0.4.1,
    left out), the two heads."""

    def __init__(self):
        from torchvision import models

        super().__init__()
        self.feature_extractor = models.resnet34(weights=None)
        self.feature_extractor.avgpool = nn.AdaptiveAvgPool2d(1)
        self.feature_extractor.fc = nn.Linear(self.feature_extractor.fc.in_features, 2048)
        self.fc_xyz = nn.Linear(2048, 3)
        self.fc_wpqr = nn.Linear(2048, 3)

    def forward(self, x):
        x = F.relu(self.feature_extractor(x))
        return torch.cat((self.fc_xyz(x), self.fc_wpqr(x)), 1)


class TheirMapNet(nn.Module):
    """MapNet(mapnet=posenet): (N, T, C, H, W) -> (N, T, 6), each frame through the PoseNet."""

    def __init__(self, posenet: nn.Module):
        super().__init__()
        self.mapnet = posenet

    def forward(self, x):
        s = x.size()
        return self.mapnet(x.view(-1, *s[2:])).view(s[0], s[1], -1)


def their_network(mapnet: bool, seed: int) -> nn.Module:
    """A random-weight geomapnet PoseNet (or MapNet around it) whose outputs vary with the image: random
    features share a large common part, so the heads are rescaled (and their bias set) to outputs of mean 0 and
    spread 0.5 per unit over a few generated images like the test scene's (not its own)."""
    torch.manual_seed(seed)
    posenet = TheirPoseNet().eval()
    rng = np.random.default_rng(seed)
    from PIL import Image

    x = torch.stack([torch.from_numpy(np.array(Image.fromarray(textured(rng)).resize((341, 256), Image.BILINEAR)))
                     .permute(2, 0, 1).float() / 255 for _ in range(4)])  # as the scene's images reach the network
    with torch.no_grad():
        features = F.relu(posenet.feature_extractor((x - 0.45) / 0.25))
        for head in (posenet.fc_xyz, posenet.fc_wpqr):
            y = features @ head.weight.T
            scale = SPREAD / y.std(0)
            head.weight.mul_(scale[:, None])
            head.bias.copy_(-y.mean(0) * scale)
    return TheirMapNet(posenet).eval() if mapnet else posenet


def trainer_checkpoint(path: Path, model: nn.Module, criterion: dict[str, float], epoch: int = 300,
                       prefix: str = "") -> Path:
    """common/train.py's save_checkpoint, in torch 0.4's format (a pickle, protocol 2): ``epoch``,
    ``model_state_dict`` (``prefix``: DataParallel's ``module.`` when wrapped), ``optim_state_dict``,
    ``criterion_state_dict`` (its loss weights, one-element tensors)."""
    state = {prefix + k: v for k, v in model.state_dict().items()}
    optim = torch.optim.Adam(model.parameters()).state_dict()
    torch.save({"epoch": epoch, "model_state_dict": state, "optim_state_dict": optim,
                "criterion_state_dict": {k: torch.tensor([v]) for k, v in criterion.items()}},
               path, _use_new_zipfile_serialization=False, pickle_protocol=2)
    return path


def mat2quat(R: np.ndarray) -> np.ndarray:
    """A rotation matrix's unit quaternion (w, x, y, z), w >= 0. geomapnet calls transforms3d's ``mat2quat``;
    on rotation matrices (these are, to the pose files' 7 digits) every exact method agrees to rounding."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return -q if q[0] < 0 else q


def qlog(q: np.ndarray) -> np.ndarray:
    return np.zeros(3) if all(q[1:] == 0) else np.arccos(q[0]) * q[1:] / np.linalg.norm(q[1:])


def qexp(q: np.ndarray) -> np.ndarray:
    """common/pose_utils.qexp under numpy 1: ``np.cos`` of the float32 norm stays float32, ``n / np.pi`` is
    float64 (a numpy scalar with a Python float), so the vector part is float64."""
    n = np.linalg.norm(q)
    return np.hstack((np.cos(n), np.sinc(np.float64(n) / np.pi) * q))


def process_poses(poses_in: np.ndarray, mean_t, std_t) -> np.ndarray:
    """(N, 12) rows of the 4x4 pose files -> (N, 6): translation normalised by pose_stats, log quaternion on
    the w >= 0 hemisphere (no VO alignment: R = I, t = 0, s = 1)."""
    out = np.zeros((len(poses_in), 6))
    out[:, :3] = poses_in[:, [3, 7, 11]]
    for i, row in enumerate(poses_in):
        q = mat2quat(row.reshape(3, 4)[:3, :3])
        q *= np.sign(q[0])
        out[i, 3:] = qlog(q)
    out[:, :3] = (out[:, :3] - mean_t) / std_t
    return out


def quaternion_angular_error(q1, q2) -> float:
    d = min(1.0, max(-1.0, abs(np.dot(q1, q2))))
    return 2 * np.arccos(d) * 180 / np.pi


def geomapnet_eval(model: nn.Module, scene_dir: Path, seqs: list[int], stats_dir: Path, mapnet: bool) -> dict:
    """scripts/eval.py (batch 1) over SevenScenes(train=False): its transform on torchvision's default loader,
    the targets of process_poses as float32 tensors, MF's tuples for MapNet (the middle output kept), ``qexp``,
    the un-normalisation with pose_stats.txt and its two errors."""
    from PIL import Image
    from torchvision import transforms

    stats = np.loadtxt(stats_dir / "stats.txt")
    transform = transforms.Compose([transforms.Resize(256), transforms.ToTensor(),
                                    transforms.Normalize(mean=stats[0], std=np.sqrt(stats[1]))])
    pose_m, pose_s = np.loadtxt(stats_dir / "pose_stats.txt")
    images, raw = [], []
    for seq in seqs:
        folder = scene_dir / f"seq-{seq:02d}"
        count = len([n for n in os.listdir(folder) if n.find("pose") >= 0])
        raw += [np.loadtxt(folder / f"frame-{i:06d}.pose.txt").flatten()[:12] for i in range(count)]
        images += [folder / f"frame-{i:06d}.color.png" for i in range(count)]
    targets = process_poses(np.asarray(raw), pose_m, pose_s)

    def item(i):
        img = transform(Image.open(images[i]).convert("RGB"))  # torchvision's default_loader
        return img, torch.from_numpy(targets[i]).float()

    n = len(images)
    pred, targ = np.zeros((n, 7)), np.zeros((n, 7))
    for index in range(n):
        if mapnet:  # MF.get_indices: offsets centred on the middle one, clipped to the dataset
            offsets = np.insert(SKIP * np.ones(STEPS - 1), 0, 0).cumsum()
            offsets -= offsets[len(offsets) // 2]
            idx = np.minimum(np.maximum(index + offsets.astype(int), 0), n - 1)
            clip = [item(i) for i in idx]
            data = torch.stack([c[0] for c in clip])[None]
            target = torch.stack([c[1] for c in clip])[None]
        else:
            data, target = (x[None] for x in item(index))
        with torch.no_grad():
            output = model(data)
        s = output.size()
        output = output.numpy().reshape((-1, s[-1]))
        target = target.numpy().reshape((-1, s[-1]))
        output = np.hstack((output[:, :3], np.asarray([qexp(p[3:]) for p in output])))
        target = np.hstack((target[:, :3], np.asarray([qexp(p[3:]) for p in target])))
        output[:, :3] = output[:, :3] * pose_s + pose_m
        target[:, :3] = target[:, :3] * pose_s + pose_m
        pred[index], targ[index] = output[len(output) // 2], target[len(target) // 2]
    t_loss = np.asarray([np.linalg.norm(p - t) for p, t in zip(pred[:, :3], targ[:, :3])])
    q_loss = np.asarray([quaternion_angular_error(p, t) for p, t in zip(pred[:, 3:], targ[:, 3:])])
    return {"pred": pred, "targ": targ, "t_loss": t_loss, "q_loss": q_loss}


# ---------------------------------------------------------------- the fidelity test


def run_cli(args: list[str]) -> tuple[int, str]:
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = atloc_main(args)
    return code, printed.getvalue()


def our_predictions(run: Path) -> dict[str, np.ndarray]:
    """The predictions CSVs of the test split (seq-02 then seq-03), concatenated: t, q (w first), both errors."""
    from atloc.runs.predictions import read_predictions_csv

    parts = [read_predictions_csv(run / "predictions" / f"{seq}.csv") for seq in ("seq-02", "seq-03")]
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return {"t": np.stack([cat[f"t{a}_pred"] for a in "xyz"], 1), "q": np.stack([cat[f"q{a}_pred"] for a in "wxyz"], 1),
            "t_true": np.stack([cat[f"t{a}"] for a in "xyz"], 1), "t_err": cat["t_error_m"],
            "r_err": cat["r_error_deg"]}


@pytest.mark.parametrize("family, prefix", [("posenet", "module."), ("mapnet", "")])
def test_eval_of_an_imported_checkpoint_equals_geomapnets_eval_loop(scene, stats, tmp_path, family, prefix):
    mapnet = family == "mapnet"
    model = their_network(mapnet, seed=11 if mapnet else 12)
    weights = {"sax": 0.0, "saq": -3.0} | ({"srx": 0.0, "srq": -3.0} if mapnet else {})
    ck = trainer_checkpoint(tmp_path / "epoch_300.pth.tar", model, weights, prefix=prefix)
    run = tmp_path / "run"
    code, printed = run_cli(["import", str(ck), "--model", family, "--dataset", "7scenes", "--root", str(scene),
                             "--scene", "chess", "--out", str(run), "--stats", str(stats)])
    assert code == 0
    assert f"imported {family} (epoch 300)" in printed and "saq -3.0000" in printed
    assert "CC BY-NC-SA 4.0" in printed and "as geomapnet's eval.py did" in printed

    code, printed = run_cli(["eval", str(run), "--no-progress", "--workers", "0"])  # geomapnet: the default
    assert code == 0
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["protocol"] == "geomapnet" and metrics["input_size"] == [256, 341]
    assert metrics["differs_from_own"] == {"test-time preprocessing": "release without crop"}
    assert printed.splitlines()[0] == ("protocol geomapnet: differs from this project's own protocol in test-time "
                                       "preprocessing release without crop (own: atloc)")
    assert "the whole resized image, 341x256, no crop" in printed
    assert list(metrics["sequences"]) == ["seq-02", "seq-03"]  # the dataset's own TestSplit.txt, as geomapnet
    ours = our_predictions(run)

    ref = geomapnet_eval(model, scene / "chess", [2, 3], stats, mapnet)
    np.testing.assert_allclose(ours["t"], ref["pred"][:, :3], atol=1e-5)
    sign = np.sign((ours["q"] * ref["pred"][:, 3:]).sum(1, keepdims=True))  # q and -q are one rotation
    np.testing.assert_allclose(ours["q"] * sign, ref["pred"][:, 3:], atol=1e-5)
    np.testing.assert_allclose(ours["t_true"], ref["targ"][:, :3], atol=1e-5)
    np.testing.assert_allclose(ours["t_err"], ref["t_loss"], atol=1e-5)
    np.testing.assert_allclose(np.radians(ours["r_err"]), np.radians(ref["q_loss"]), atol=1e-5)
    overall = metrics["overall"]
    np.testing.assert_allclose([overall["median_t_m"], overall["mean_t_m"]],
                               [np.median(ref["t_loss"]), np.mean(ref["t_loss"])], atol=1e-5)
    np.testing.assert_allclose([overall["median_r_deg"], overall["mean_r_deg"]],
                               [np.median(ref["q_loss"]), np.mean(ref["q_loss"])], atol=1e-3)
    assert np.ptp(ref["pred"][:, :3], axis=0).max() > 0.01  # the frames' predictions differ: the input matters

    # the control: the own protocol shows the network the run's 256 centre crop, and its predictions move
    code, printed = run_cli(["eval", str(run), "--protocol", "own", "--no-progress", "--workers", "0"])
    assert code == 0 and "the whole resized image" not in printed
    assert json.loads((run / "metrics.json").read_text())["input_size"] == [256, 256]
    cropped = our_predictions(run)
    same, control = np.abs(ours["t"] - ref["pred"][:, :3]).max(), np.abs(cropped["t"] - ref["pred"][:, :3]).max()
    print(f"{family}: max |t - geomapnet's| {same:.2e} m; the own protocol's centre crop: {control:.3f} m")  # -s
    assert control > 1e-2


def test_the_imported_run_holds_geomapnets_weights_statistics_and_provenance(scene, stats, posenet, tmp_path):
    from atloc.runs import open_run

    model = TheirMapNet(posenet)
    ck = trainer_checkpoint(tmp_path / "epoch_250.pth.tar", model, {"sax": -0.5, "saq": -2.5, "srx": 0.25,
                                                                     "srq": -1.5}, epoch=250, prefix="module.")
    code, _ = run_cli(["import", str(ck), "--model", "mapnet", "--dataset", "7scenes", "--root", str(scene),
                       "--scene", "chess", "--out", str(tmp_path / "run"), "--stats", str(stats)])
    assert code == 0
    run = open_run(tmp_path / "run")
    assert run.model_name == "mapnet" and run.epoch == 249  # 0-based: the last of 250 epochs
    cfg = run.config
    assert (cfg.data.preprocess, cfg.data.resize, cfg.data.crop_size, cfg.dropout) == ("release", 256, 256, 0.0)
    for k, v in model.mapnet.state_dict().items():  # module.mapnet. stripped, every tensor as saved
        torch.testing.assert_close(run.model.state_dict()[k], v, rtol=0, atol=0)
    np.testing.assert_allclose(run.stats.image.std, np.sqrt(VARIANCE))
    np.testing.assert_allclose(run.stats.pose.t_mean, POSE_MEAN)
    np.testing.assert_allclose(run.stats.pose.t_std, POSE_STD)
    provenance = json.loads((run.dir.path / "import.json").read_text())
    assert provenance["protocol"] == "geomapnet" and provenance["prefixes"] == ["module.", "mapnet."]
    assert provenance["licence"] == "CC BY-NC-SA 4.0 (NVlabs/geomapnet); the weights keep their licence"
    assert provenance["loss_weights"] == {"sax": -0.5, "saq": -2.5, "srx": 0.25, "srq": -1.5}
    assert provenance["pose_stats"]["source"] == str(stats / "pose_stats.txt")
    assert provenance["splits"] is None  # 7-Scenes: the dataset's own split files, as geomapnet's loader
    assert any("pose_graph" in n for n in provenance["notes"])
    saved = torch.load(tmp_path / "run" / "checkpoints" / "last.pt", weights_only=True)
    assert saved["criterion_state_dict"]["beta_rel"].item() == 0.25


@pytest.mark.parametrize("prefix, family", [("", "posenet"), ("module.", "posenet"), ("mapnet.", "mapnet"),
                                            ("module.mapnet.", "mapnet")])
def test_the_variant_and_prefixes_come_from_the_keys(tmp_path, posenet, prefix, family):
    from atloc.runs.geomapnet_import import load_geomapnet_checkpoint

    ck = trainer_checkpoint(tmp_path / "ck.pth.tar", posenet, {"sax": 0.0, "saq": -3.0}, prefix=prefix)
    loaded = load_geomapnet_checkpoint(ck)
    assert loaded.name == family and "".join(loaded.prefixes) == prefix
    x = torch.rand(1, 3, 64, 80)
    with torch.no_grad():
        torch.testing.assert_close(loaded.model(x), posenet(x))


def test_a_checkpoint_from_torch_0_4_0_without_batch_counters_loads(tmp_path, posenet):
    from atloc.runs.geomapnet_import import load_geomapnet_checkpoint

    state = {k: v for k, v in posenet.state_dict().items() if not k.endswith("num_batches_tracked")}
    torch.save({"epoch": 5, "model_state_dict": state}, tmp_path / "ck.pth.tar")
    assert load_geomapnet_checkpoint(tmp_path / "ck.pth.tar", "posenet").epoch == 5


class Payload:
    """Unpickling this runs ``touch <marker>``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.mark.parametrize("case, expected", [
    ("posenet-given-mapnet", "its keys are geomapnet MapNet's (keys mapnet.*), not PoseNet's: import it with "
                             "--model mapnet"),
    ("mapnet-given-posenet", "its keys are geomapnet PoseNet's (no key under mapnet.), not MapNet's: import it "
                             "with --model posenet"),
    ("missing-key", "weights do not fit geomapnet's PoseNet: missing keys fc_xyz.bias"),
    ("extra-key", "weights do not fit geomapnet's PoseNet: extra keys feature_extractor.extra.weight"),
    ("atloc-keys", "import it with --model atloc"),
    ("pickled-code", "not loaded: holds Python objects beyond tensors (posix.system)"),
    ("no-state-dict", "no 'model_state_dict'"),
    ("stats-shape", "stats.txt: holds 3x3 numbers"),
    ("pose-stats-nan", "pose_stats.txt: holds a value that is not finite"),
    ("no-pose-stats", "pose_stats.txt: no such statistics file"),
    ("unknown-scene", "no recorded geomapnet statistics"),
])
def test_bad_inputs_are_one_line_and_write_nothing(scene, stats, posenet, tmp_path, capsys, case, expected):
    import shutil

    folder = tmp_path / "stats"
    shutil.copytree(stats, folder)
    ck = tmp_path / "ck.pth.tar"
    model_flag = "posenet"
    state = posenet.state_dict()
    if case == "posenet-given-mapnet":
        state = {"mapnet." + k: v for k, v in state.items()}
    elif case == "mapnet-given-posenet":
        model_flag = "mapnet"
    elif case == "missing-key":
        state = {k: v for k, v in state.items() if k != "fc_xyz.bias"}
    elif case == "extra-key":
        state = {**state, "feature_extractor.extra.weight": torch.zeros(2)}
    elif case == "atloc-keys":
        from atloc.models import build_model

        state = build_model("atloc", pretrained=False, init_weights=False).state_dict()
    elif case == "pickled-code":
        state = {"fc_xyz.weight": Payload(tmp_path / "PAYLOAD_RAN")}
    elif case == "stats-shape":
        np.savetxt(folder / "stats.txt", np.ones((3, 3)))
    elif case == "pose-stats-nan":
        (folder / "pose_stats.txt").write_text("0.1 nan 0.2\n1 1 1\n")
    elif case == "no-pose-stats":
        (folder / "pose_stats.txt").unlink()
    torch.save({"weights": state} if case == "no-state-dict" else {"epoch": 1, "model_state_dict": state}, ck)
    out = tmp_path / "run"
    args = ["import", str(ck), "--model", model_flag, "--dataset", "7scenes", "--root", str(scene), "--scene",
            "chess", "--out", str(out), "--stats", str(folder)]
    if case == "unknown-scene":
        (tmp_path / "data" / "kitchen").mkdir(parents=True)
        args = args[:-2]
        args[args.index("--root") + 1], args[args.index("--scene") + 1] = str(tmp_path / "data"), "kitchen"
    before = sorted(p.name for p in tmp_path.iterdir())
    assert atloc_main(args) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    named = {"stats-shape": folder / "stats.txt", "pose-stats-nan": folder / "pose_stats.txt",
             "no-pose-stats": folder / "pose_stats.txt", "unknown-scene": "--scene kitchen"}.get(case, ck)
    assert str(named) in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before and not out.exists()
    assert not (tmp_path / "PAYLOAD_RAN").exists()


def test_without_model_a_mapnet_checkpoint_is_refused_saying_so(scene, posenet, tmp_path, capsys):
    ck = trainer_checkpoint(tmp_path / "ck.pth.tar", TheirMapNet(posenet), {"sax": 0.0, "saq": -3.0})
    assert atloc_main(["import", str(ck), "--dataset", "7scenes", "--root", str(scene), "--scene", "chess",
                       "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert "import it with --model mapnet" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


def test_an_imported_robotcar_run_is_scored_as_geomapnet(posenet, tmp_path, capsys):
    """RobotCar without --stats: geomapnet's recorded files of loop (its pose_stats.txt, not the release's; its
    test split, LOOP1 alone, not the scene's LOOP2 then LOOP1). Its loader is the release's, so the protocol
    scores the release's ground truth with the release's pairing: LOOP1 is the split's first sequence, so pose j
    on the image of frame j - 1 (pose 0 on its own first image), on the whole resized image."""
    from atloc.runs.predictions import read_predictions_csv

    root = tmp_path / "rc"
    loop1, loop2 = LOOP1_FOLDER, LOOP2_FOLDER
    textured_robotcar_loop(root, train=[loop2], test=[loop2, loop1], image_seed=6)
    ck = trainer_checkpoint(tmp_path / "epoch_300.pth.tar", posenet, {"sax": 0.0, "saq": -3.0})
    assert atloc_main(["import", str(ck), "--model", "posenet", "--dataset", "robotcar", "--root", str(root),
                       "--scene", "loop", "--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    provenance = json.loads((tmp_path / "run" / "import.json").read_text())
    assert provenance["pose_stats"]["mean"] == [5736292.7439845, 620252.9973381, 110.560964]  # geomapnet's file
    assert provenance["pose_stats"]["std"] == [110.9041306, 98.5296895, 1.3837798]
    assert provenance["splits"]["test"] == [loop1]
    assert provenance["splits"]["source"].startswith("NVlabs/geomapnet@13615aa1427199839eb80b149f58d839076557fb")

    preds = {}
    for label, extra in (("geomapnet", []), ("exact", ["--pairing", "exact"])):
        assert atloc_main(["eval", str(tmp_path / "run"), "--no-progress", "--workers", "0", *extra]) == 0
        printed = capsys.readouterr().out
        metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
        assert metrics["protocol"] == "geomapnet" and list(metrics["sequences"]) == [loop1]
        assert metrics["ground_truth"] == "release" and metrics["input_size"] == [256, 341]
        assert metrics["pairing"] == ("release" if label == "geomapnet" else "exact")
        if label == "geomapnet":
            assert printed.splitlines()[0] == (
                "protocol geomapnet: differs from this project's own protocol in ground truth release (own: sdk), "
                "pairing release (own: exact), test-time preprocessing release without crop (own: atloc); unlike "
                "geomapnet: images not undistorted (no --camera-models): geomapnet undistorted them with the SDK's "
                "camera model")
            assert f"test split: {loop1} (NVlabs/geomapnet@13615aa" in printed
        preds[label] = read_predictions_csv(tmp_path / "run" / "predictions" / f"LOOP1_{loop1}.csv")
    shifted, own = (np.stack([preds[k][f"t{a}_pred"] for a in "xyz"], 1) for k in ("geomapnet", "exact"))
    np.testing.assert_allclose(shifted[1:], own[:-1], atol=1e-5)  # pose j on image j - 1
    np.testing.assert_allclose(shifted[0], own[0], atol=1e-5)  # pose 0 on the list's inserted first image
    assert np.abs(shifted[1:] - own[1:]).max() > 1e-4

    # split files in --stats DIR win over the recorded ones, and the protocol evaluates them
    folder = tmp_path / "stats"
    folder.mkdir()
    np.savetxt(folder / "stats.txt", np.vstack((MEAN, VARIANCE)))
    np.savetxt(folder / "pose_stats.txt", np.vstack(((0.0, 1.0, 2.0), (10.0, 10.0, 1.0))), fmt="%8.7f")
    (folder / "train_split.txt").write_text(f"{loop1}\n")
    (folder / "test_split.txt").write_text(f"# {loop1}\n{loop2}\n")
    assert atloc_main(["import", str(ck), "--model", "posenet", "--dataset", "robotcar", "--root", str(root),
                       "--scene", "loop", "--out", str(tmp_path / "run2"), "--stats", str(folder)]) == 0
    assert atloc_main(["eval", str(tmp_path / "run2"), "--no-progress", "--workers", "0"]) == 0
    metrics = json.loads((tmp_path / "run2" / "metrics.json").read_text())
    assert list(metrics["sequences"]) == [loop2] and metrics["split_source"] == str(folder)
