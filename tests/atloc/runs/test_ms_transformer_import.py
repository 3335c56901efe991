"""``atloc import --model ms-transformer``: a raw state dict as MS-Transformer's main.py saves it becomes a run
that ``atloc eval`` scores as its test loop does, its label CSVs read and checked against the scene, bad input
one line; and its spatial attention through ``atloc explain attention``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from atloc.cli import main as atloc_main
from atloc.runs.predictions import read_predictions_csv
from tests.atloc.models.test_ms_transformer import build_ref, ref_config
from tests.helpers import textured_sevenscenes_scene

FRAMES = {1: 2, 2: 2, 3: 2}
#: a 7-scene EMS-Transformer with one layer per transformer (the released sizes otherwise): chess is scene 0
CONFIG = ref_config("ems", 7, (1, 1), (1, 1))
CHESS = 0


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    return textured_sevenscenes_scene(tmp_path_factory.mktemp("seven"), "chess", FRAMES, train=[1], test=[2, 3],
                                      image_seed=5)


@pytest.fixture(scope="module")
def reference(scene):
    """Their network (the written-out copy, tests/atloc/models/test_ms_transformer.py) with seeded weights and
    batch norms calibrated on the scene's images, so its outputs and maps depend on the image."""
    torch.manual_seed(4)
    ref = build_ref(CONFIG).eval()
    frames = [original_input(p) for p in sorted((scene / "chess").glob("seq-*/*.color.png"))]
    for bn in ref.modules():
        if isinstance(bn, torch.nn.BatchNorm2d):
            bn.reset_running_stats()
            bn.momentum = None
            bn.train()
    with torch.no_grad():
        ref.backbone[0].body.extract_endpoints(torch.stack(frames))
        for head in (ref.regressor_head_t, ref.regressor_head_rot):
            head.fc_o.bias.add_(torch.randn_like(head.fc_o.bias))  # poses away from 0: errors of metres
        for transformer in (ref.transformer_t, ref.transformer_rot):  # peaked cross-attention: maps with a place
            attn = transformer.decoder.layers[-1].multihead_attn
            attn.in_proj_weight[:attn.embed_dim].mul_(8.0)
    return ref.eval()


@pytest.fixture(scope="module")
def checkpoint(reference, tmp_path_factory) -> Path:
    """What their main.py saves: ``torch.save(model.state_dict(), ...)``."""
    path = tmp_path_factory.mktemp("ms") / "ems_final.pth"
    torch.save(reference.state_dict(), path)
    return path


def original_input(path: Path) -> torch.Tensor:
    """Their test transform (util/utils.py): skimage's imread, ToPILImage, Resize(256), CenterCrop(224),
    ToTensor, Normalize(ImageNet)."""
    import torchvision.transforms as T
    from skimage.io import imread

    transform = T.Compose([T.ToPILImage(), T.Resize(256), T.CenterCrop(224), T.ToTensor(),
                           T.Normalize(mean=[0.485, 0.456, 0.406], std=[0.229, 0.224, 0.225])])
    return transform(imread(path))


def original_test_loop(ref, paths: list[Path], poses: np.ndarray) -> dict[str, np.ndarray]:
    """Their main.py test branch, batch 1, with utils.pose_err; the scene given (ours is fixed at import; their
    loop lets the classifier choose)."""
    t_err, r_err, pred = [], [], []
    with torch.no_grad():
        for path, pose in zip(paths, poses):
            x = original_input(path)[None]
            est = ref({"img": x, "scene": torch.tensor([CHESS])})["pose"]
            q_true = Rotation.from_matrix(pose[:3, :3]).as_quat()[[3, 0, 1, 2]]
            gt = torch.tensor(np.r_[pose[:3, 3], q_true], dtype=torch.float32)[None]
            t_err.append(float(torch.norm(est[:, :3] - gt[:, :3], dim=1)))
            q1 = torch.nn.functional.normalize(est[:, 3:], p=2, dim=1)
            q2 = torch.nn.functional.normalize(gt[:, 3:], p=2, dim=1)
            r_err.append(float(2 * torch.acos(torch.abs((q1 * q2).sum(1))) * 180 / np.pi))
            pred.append(est[0].numpy())
    return {"t_error_m": np.array(t_err), "r_error_deg": np.array(r_err), "pose": np.array(pred)}


def read_poses(scene: Path, seqs=("seq-02", "seq-03")) -> tuple[list[Path], np.ndarray]:
    paths = [p for s in seqs for p in sorted((scene / "chess" / s).glob("*.color.png"))]
    poses = np.stack([np.loadtxt(str(p).replace(".color.png", ".pose.txt")) for p in paths])
    return paths, poses


@pytest.fixture(scope="module")
def imported(scene, checkpoint, tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("imported") / "ms"
    assert atloc_main(["import", str(checkpoint), "--model", "ms-transformer", "--dataset", "7scenes", "--root",
                       str(scene), "--scene", "chess", "--out", str(run)]) == 0
    return run


def predictions(run: Path) -> dict[str, np.ndarray]:
    parts = [read_predictions_csv(p) for p in sorted((run / "predictions").glob("*.csv"))]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_eval_equals_the_original_test_loop_and_our_own_crop_differs(scene, reference, imported, tmp_path):
    import shutil

    provenance = json.loads((imported / "import.json").read_text())
    assert provenance["protocol"] == "ms-transformer" and provenance["architecture"]["scene"] == CHESS
    assert "no licence file" in provenance["licence"]
    assert atloc_main(["eval", str(imported), "--no-progress", "--workers", "0"]) == 0
    metrics = json.loads((imported / "metrics.json").read_text())
    assert metrics["protocol"] == "ms-transformer" and metrics["model"] == "ms-transformer"
    ours = predictions(imported)
    paths, poses = read_poses(scene)
    theirs = original_test_loop(reference, paths, poses)
    np.testing.assert_allclose(ours["t_error_m"], theirs["t_error_m"], atol=1e-5)
    np.testing.assert_allclose(ours["r_error_deg"], theirs["r_error_deg"], atol=1e-4)
    np.testing.assert_allclose(np.c_[ours["tx_pred"], ours["ty_pred"], ours["tz_pred"]], theirs["pose"][:, :3],
                               atol=1e-5)
    q = theirs["pose"][:, 3:] / np.linalg.norm(theirs["pose"][:, 3:], axis=1, keepdims=True)
    q *= np.sign(q[:, :1])
    np.testing.assert_allclose(np.c_[ours["qw_pred"], ours["qx_pred"], ours["qy_pred"], ours["qz_pred"]], q,
                               atol=1e-5)
    assert theirs["t_error_m"].min() > 0.1  # errors of a network that depends on the image, not all alike
    assert np.ptp(theirs["pose"][:, 0]) > 1e-3
    # the control: this project's own resize and crop (OpenCV area, floor-centred) give other poses
    own = tmp_path / "own"
    shutil.copytree(imported, own)
    cfg = json.loads((own / "config.json").read_text())
    cfg["data"]["preprocess"] = "atloc"
    (own / "config.json").write_text(json.dumps(cfg))
    assert atloc_main(["eval", str(own), "--no-progress", "--workers", "0"]) == 0
    assert np.abs(predictions(own)["tx_pred"] - ours["tx_pred"]).max() > 1e-4


def test_the_crop_is_centred_as_torchvision_rounds():
    from atloc.data.transforms import crop_origin

    # a 341x256 image (640x480 resized), crop 224: margins 117 and 32; Python 3 rounds 58.5 to 58
    assert crop_origin(256, 341, 224, train=False, preprocess="torchvision") == (16, 58)
    assert crop_origin(256, 343, 224, train=False, preprocess="torchvision") == (16, 60)  # 59.5 -> 60
    assert crop_origin(256, 343, 224, train=False, preprocess="release") == (16, 60)
    assert crop_origin(256, 341, 224, train=False, preprocess="release") == (16, 59)  # Python 2: half away


def write_labels(path: Path, scene: Path, shift: float = 0.0, rows: list[str] | None = None) -> Path:
    """A label CSV as theirs (scene, split, seq, img_path, t1..t3, q1..q4), poses from the pose files through
    scipy (camera-to-world: the camera centre and its rotation, w first)."""
    lines = ["scene,split,seq,img_path,t1,t2,t3,q1,q2,q3,q4"]
    for split, seqs in (("train", ["seq-01"]), ("test", ["seq-02", "seq-03"])):
        paths, poses = read_poses(scene, seqs)
        for p, pose in zip(paths, poses):
            q = Rotation.from_matrix(pose[:3, :3]).as_quat()[[3, 0, 1, 2]]
            t = pose[:3, 3] + shift
            lines.append(",".join(["chess", split, p.parent.name, f"chess/{p.parent.name}/{p.name}",
                                   *(repr(float(v)) for v in (*t, *q))]))
    lines += rows or []
    path.write_text("\n".join(lines) + "\n")
    return path


def test_label_files_are_read_and_checked_against_the_scene(scene, checkpoint, tmp_path, capsys):
    labels = write_labels(tmp_path / "abs_7scenes_pose.csv_chess_test.csv", scene,
                          rows=["fire,test,seq-01,fire/seq-01/frame-000000.color.png,0,0,0,1,0,0,0"])
    run = tmp_path / "run"
    assert atloc_main(["import", str(checkpoint), "--model", "ms-transformer", "--dataset", "7scenes", "--root",
                       str(scene), "--scene", "chess", "--out", str(run), "--labels", str(labels)]) == 0
    got = json.loads((run / "import.json").read_text())["labels"]
    assert got["frames"] == 6 and got["test_sequences"] == ["seq-02", "seq-03"]  # fire's row is not chess's
    assert got["max_position_difference_m"] < 1e-9 and got["max_rotation_difference_deg"] < 1e-4
    capsys.readouterr()
    bad = write_labels(tmp_path / "shifted.csv", scene, shift=0.01)
    assert atloc_main(["import", str(checkpoint), "--model", "ms-transformer", "--dataset", "7scenes", "--root",
                       str(scene), "--scene", "chess", "--out", str(tmp_path / "run2"), "--labels", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "shifted.csv" in err and "differ" in err
    assert not (tmp_path / "run2").exists()


@pytest.mark.parametrize("row,expected", [
    ("chess,test,seq-02,chess/seq-02/frame-000000.color.png,0,0,0,1,0,0", "line 8: a field is missing"),
    ("chess,test,seq-02,chess/seq-02/frame-000000.color.png,0,0,0,0.9,0,0,0", "line 8: quaternion of norm 0.9000"),
    ("chess,test,seq-02,chess/seq-02/frame-000000.color.png,0,nan,0,1,0,0,0", "line 8: the pose holds NaN"),
])
def test_bad_label_lines_name_the_file_and_line(scene, checkpoint, tmp_path, capsys, row, expected):
    labels = write_labels(tmp_path / "labels.csv", scene, rows=[row])
    code = atloc_main(["import", str(checkpoint), "--model", "ms-transformer", "--dataset", "7scenes", "--root",
                       str(scene), "--scene", "chess", "--out", str(tmp_path / "run"), "--labels", str(labels)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "labels.csv" in err and expected in err, err
    assert not (tmp_path / "run").exists()


class Payload:
    """Code in a pickle: what weights_only refuses."""

    def __reduce__(self):
        return (print, ("ran",))


@pytest.mark.parametrize("case,expected", [
    ("release", "not an MS-Transformer checkpoint"),
    ("missing", "missing"),
    ("extra", "unexpected"),
    ("code", "Python objects beyond tensors"),
    ("scene", "not a scene of this checkpoint"),
])
def test_bad_checkpoints_are_one_line_and_write_nothing(scene, reference, tmp_path, capsys, case, expected):
    from atloc.models import build_model

    state = dict(reference.state_dict())
    path = tmp_path / "ck.pth"
    extra = []
    if case == "release":  # an AtLoc release checkpoint given --model ms-transformer
        torch.save({"epoch": 3, "model_state_dict": build_model("atloc", pretrained=False).state_dict()}, path)
    elif case == "missing":
        state.pop("transformer_rot.decoder.norm.bias")
        torch.save(state, path)
    elif case == "extra":
        state["decoy.weight"] = torch.zeros(2)
        torch.save(state, path)
    elif case == "code":
        torch.save({**state, "note": Payload()}, path)
    else:
        torch.save(state, path)
        extra = ["--ms-scene", "kitchen"]
    code = atloc_main(["import", str(path), "--model", "ms-transformer", "--dataset", "7scenes", "--root",
                       str(scene), "--scene", "chess", "--out", str(tmp_path / "run"), *extra])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and expected in err, err
    assert "Traceback" not in err and not (tmp_path / "run").exists()
    if case != "scene":
        assert str(path) in err


def test_spatial_attention_is_the_decoders_and_is_drawn(imported, reference, scene):
    """``atloc explain attention`` on an MS-Transformer run: the position and orientation maps are the
    reference's last decoder layer's cross-attention of the chess query (captured by a hook on its
    multihead_attn, another way than ours), upsampled to the crop; PNGs drawn, entropies below uniform."""
    from explain.attention import spatial_attention_maps
    from explain.cache import open_sequence
    from atloc.runs import open_run

    assert atloc_main(["explain", "attention", "--run", str(imported), "--seq", "seq-02", "--frames", "0", "1",
                       "--no-progress"]) == 0
    out = imported / "explain" / "attention"
    assert len(list(out.glob("spatial_position_*_frame_*.png"))) == 2
    assert len(list(out.glob("spatial_orientation_*_frame_*.png"))) == 2
    summary = json.loads((out / "summary.json").read_text())
    (label, s), = summary.items()
    assert s["uniform_entropy_position"] == pytest.approx(np.log(14 * 14))
    assert s["uniform_entropy_orientation"] == pytest.approx(np.log(28 * 28))
    assert 0 < s["mean_entropy_position"] < s["uniform_entropy_position"]
    ref_run = open_sequence(open_run(imported), "seq-02")
    got = spatial_attention_maps(ref_run, [0, 1])
    captured = {}

    def hook(name):
        def record(module, inputs, output):
            captured[name] = output[1]  # (B, queries, positions), averaged over the heads
        return record

    layers = {"position": reference.transformer_t.decoder.layers[-1].multihead_attn,
              "orientation": reference.transformer_rot.decoder.layers[-1].multihead_attn}
    handles = [m.register_forward_hook(hook(n)) for n, m in layers.items()]
    paths, _ = read_poses(scene, ["seq-02"])
    try:
        with torch.no_grad():
            reference({"img": torch.stack([original_input(p) for p in paths]), "scene": torch.tensor([CHESS] * 2)})
    finally:
        for h in handles:
            h.remove()
    import cv2

    for name, side in (("position", 14), ("orientation", 28)):
        maps = captured[name][:, CHESS].reshape(2, side, side).numpy()
        # upsampled another way: OpenCV's bilinear (half-pixel centres, as torch's align_corners=False), / max
        want = np.stack([cv2.resize(m, (224, 224), interpolation=cv2.INTER_LINEAR) for m in maps])
        want /= want.reshape(2, -1).max(1)[:, None, None]
        assert np.ptp(want, axis=(1, 2)).min() > 0.3, name  # maps that say where: a wrong upsampling shows
        np.testing.assert_allclose(got.maps[name], want, atol=3e-3)  # stored in fp16
        np.testing.assert_allclose(got.entropy[name], [float(-(m * np.log(m)).sum()) for m in maps], rtol=1e-5)
