"""The Cambridge Landmarks reader (atloc.data.cambridge) against files written by hand in the dataset's layout.

The expected poses are worked out apart from the reader: camera-to-world rotations drawn with scipy, the file's
quaternion taken as scipy's of their transposes (the world-to-camera rotations, the direction the dataset's
files hold: vislearn/dsacstar ``datasets/setup_cambridge.py``), and a point placed ahead of each camera found on
its optical axis.
"""

from __future__ import annotations

import json
import logging

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import atloc.cli
from atloc.data.cambridge import HEADER, frame_id, nvm_focal, read_cambridge, read_pose_file
from atloc.data.readers import choose_scene, open_index, sequence_names
from atloc.errors import DatasetError

from tests.helpers import raises_dataset_error, write_metadata

HEADER_TEXT = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"


def cambridge_line(image: str, centre, cam_to_world_rotation: Rotation, scale: float = 1.0, flip: bool = False) -> str:
    """A pose line from a camera centre and a camera-to-world rotation: the quaternion of its inverse, w first."""
    x, y, z, w = cam_to_world_rotation.inv().as_quat()
    q = np.array([w, x, y, z]) * scale * (-1 if flip else 1)
    return image + " " + " ".join(repr(float(v)) for v in (*centre, *q))


def write_scene(root, scene="KingsCollege", train=(), test=(), images=True, size=(48, 32), header=HEADER_TEXT):
    """A scene folder with ``dataset_train.txt`` / ``dataset_test.txt`` holding the given lines (and, with
    ``images``, a PNG for each listed image)."""
    folder = root / scene
    folder.mkdir(parents=True, exist_ok=True)
    for name, lines in (("dataset_train.txt", train), ("dataset_test.txt", test)):
        (folder / name).write_text(header + "".join(f"{ln}\n" for ln in lines))
        if images:
            for ln in lines:
                path = folder / ln.split()[0]
                path.parent.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(path), np.full((size[1], size[0], 3), 90, np.uint8))
    return folder


@pytest.fixture
def known(tmp_path):
    """A scene of 5 training frames in two sequences with known centres and rotations (file order shuffled,
    some quaternions negated or off unit norm, as the real files' are), and 2 test frames."""
    rng = np.random.default_rng(7)
    rotations = Rotation.random(7, random_state=3)
    centres = rng.uniform(-60, 60, size=(7, 3))
    images = ["seq1/frame00002.png", "seq1/frame00001.png", "seq4/frame00010.png", "seq1/frame00003.png",
              "seq4/frame00007.png", "seq2/frame00001.png", "seq2/frame00005.png"]
    lines = [cambridge_line(im, c, r, scale=[1.0, 1.04, 0.95, 1.0, 2.01, 1.0, 1.0][i], flip=i % 2 == 1)
             for i, (im, c, r) in enumerate(zip(images, centres, rotations))]
    write_scene(tmp_path, train=lines[:5], test=lines[5:])
    truth = {im: (c, r.as_matrix()) for im, c, r in zip(images, centres, rotations)}
    return tmp_path, truth


def test_poses_are_the_cameras_centres_and_the_inverses_of_the_files_rotations(known):
    root, truth = known
    idx = read_cambridge(root, "KingsCollege", "train")
    assert idx.kind == "cambridge" and [s.name for s in idx.sequences] == ["seq1", "seq4"]
    s1, s4 = idx.sequences
    np.testing.assert_array_equal(s1.frame_ids, [1, 2, 3])  # sorted by frame number, not file order
    np.testing.assert_array_equal(s4.frame_ids, [7, 10])
    assert s1.frame_ids.dtype == np.int64 and idx.dropped == 0
    for seq in idx.sequences:
        for path, T in zip(seq.image_paths, seq.poses):
            centre, R = truth[f"{seq.name}/{path.name}"]
            np.testing.assert_allclose(T[:3, 3], centre, atol=1e-9)
            np.testing.assert_allclose(T[:3, :3], R, atol=1e-9)
            np.testing.assert_allclose(T[3], [0, 0, 0, 1])
            # a point 5 m along the camera's optical axis is, in the camera, at (0, 0, 5): world to camera R^T (X - c)
            ahead = centre + 5.0 * R[:, 2]
            np.testing.assert_allclose(T[:3, :3].T @ (ahead - T[:3, 3]), [0, 0, 5], atol=1e-9)
    assert s1.image_paths[0] == root / "KingsCollege" / "seq1" / "frame00001.png"
    test = read_cambridge(root, "KingsCollege", "test")
    assert [s.name for s in test.sequences] == ["seq2"] and list(test.sequences[0].frame_ids) == [1, 5]
    # the file's quaternions come back normalised (norms 0.95 to 2.01 were written)
    entries = read_pose_file(root / "KingsCollege" / "dataset_train.txt")
    np.testing.assert_allclose([np.linalg.norm(e[3]) for e in entries], 1.0, atol=1e-12)


def test_frame_ids_are_the_file_names_digits():
    assert frame_id("seq1/frame00042.png") == 42
    assert frame_id("img/image1_000001.png") == 1000001 and frame_id("img/image2_000001.png") == 2000001
    assert frame_id("img_north/image_north_2_0001.png") == 20001 and frame_id("seq1/last.png") is None


def test_a_sequence_named_is_read_from_the_file_that_lists_it(known):
    root, _ = known
    idx = read_cambridge(root, "KingsCollege", "train", sequences=["seq2", "seq1"])
    assert [s.name for s in idx.sequences] == ["seq2", "seq1"] and len(idx) == 5
    write_metadata(root / "KingsCollege", "cambridge", aliases={"TEST1": "seq2"})
    assert [s.name for s in open_index("cambridge", root, "KingsCollege", "test", ["TEST1"]).sequences] == ["seq2"]
    msg = raises_dataset_error(root / "KingsCollege", read_cambridge, root, "KingsCollege", "train", ["seq9"])
    assert "seq9" in msg and "seq1, seq4, seq2" in msg


def test_the_intrinsics_principal_point_at_the_centre_focal_from_the_reconstruction(known, tmp_path):
    root, _ = known
    scene = root / "KingsCollege"
    k = read_cambridge(root, "KingsCollege").intrinsics
    assert (k.width, k.height, k.cx, k.cy) == (48, 32, 24.0, 16.0)
    assert k.fx == pytest.approx(48 / (2 * np.tan(np.radians(30))))  # nominal, no reconstruction.nvm
    assert read_cambridge(root, "KingsCollege", focal=40.0).intrinsics.fx == 40.0
    (scene / "reconstruction.nvm").write_text(
        "NVM_V3\n\n3\nseq1/frame00001.jpg 1600.0 1 0 0 0 0 0 0 0 0\nseq1/frame00002.jpg 1700 1 0 0 0 0 0 0 0 0\n"
        "seq1/frame00003.jpg 1680 1 0 0 0 0 0 0 0 0\n\n999\n1 2 3 garbage ...\n")
    assert nvm_focal(scene / "reconstruction.nvm") == 1680.0
    assert read_cambridge(root, "KingsCollege").intrinsics.fx == pytest.approx(1680.0 * 48 / 1920)
    (scene / "reconstruction.nvm").write_text("something else\n")
    raises_dataset_error(scene / "reconstruction.nvm", read_cambridge, root, "KingsCollege", line=1)
    (scene / "reconstruction.nvm").unlink()
    write_metadata(scene, "cambridge", intrinsics={"fx": 9.0, "fy": 9.0, "cx": 4.0, "cy": 3.0, "width": 8,
                                                   "height": 6})
    assert read_cambridge(root, "KingsCollege").intrinsics.fx == 9.0


def test_scene_and_sequence_folders_are_recognised(known):
    root, _ = known
    assert choose_scene("cambridge", root / "KingsCollege", None) == (root, "KingsCollege")
    assert sequence_names("cambridge", root / "KingsCollege") == ["seq1", "seq2", "seq4"]


GOOD = "seq1/frame00001.png 1.0 2.0 3.0 1.0 0.0 0.0 0.0"


@pytest.mark.parametrize("bad, why", [
    ("seq1/frame00002.png 1.0 2.0 3.0 1.0 0.0 0.0", "got 7 fields"),           # a missing field
    ("seq1/frame00002.png 1.0 2.0 3.0 1.0 0.0 0.0 0.0 9", "got 9 fields"),     # one too many
    ("seq1/frame00002.png 1.0 two 3.0 1.0 0.0 0.0 0.0", "not a number: 'two'"),
    ("seq1/frame00002.png 1.0 nan 3.0 1.0 0.0 0.0 0.0", "NaN or inf"),
    ("seq1/frame00002.png 1.0 2.0 3.0 1.0 0.0 0.0 inf", "NaN or inf"),
    ("seq1/frame00002.png 1.0 2.0 3.0 3.0 0.0 0.0 0.0", "norm 3"),             # not a rotation's quaternion
    ("seq1/frame00002.png 1.0 2.0 3.0 0.1 0.0 0.0 0.2", "norm 0.2236"),
    ("seq1/frame00002.png 1.0 2.0 3.0 0.0 0.0 0.0 0.0", "norm 0"),
    ("frame00002.png 1.0 2.0 3.0 1.0 0.0 0.0 0.0", "SEQUENCE/FILE"),
    (GOOD, "listed twice (first on line 4)"),
])
def test_a_bad_line_is_one_line_naming_the_file_and_line(tmp_path, bad, why):
    folder = write_scene(tmp_path, train=[GOOD, bad], images=False)
    msg = raises_dataset_error(folder / "dataset_train.txt", read_cambridge, tmp_path, "KingsCollege",
                               require_images=False, line=5)
    assert why in msg


def test_a_file_without_its_header_or_frames_is_refused(tmp_path):
    folder = write_scene(tmp_path, train=[GOOD], images=False, header="")
    msg = raises_dataset_error(folder / "dataset_train.txt", read_cambridge, tmp_path, "KingsCollege",
                               require_images=False, line=1)
    assert "header" in msg
    folder = write_scene(tmp_path, train=[], images=False)
    assert "lists no frame" in raises_dataset_error(folder / "dataset_train.txt", read_cambridge, tmp_path,
                                                    "KingsCollege", require_images=False)
    raises_dataset_error(folder / "dataset_test.txt", read_cambridge, tmp_path, "KingsCollege", "test",
                         require_images=False)


def test_frames_with_one_number_are_refused(tmp_path):
    folder = write_scene(tmp_path, train=[GOOD, "seq1/frame0001.png 1 2 3 1 0 0 0"], images=False)
    msg = raises_dataset_error(folder / "dataset_train.txt", read_cambridge, tmp_path, "KingsCollege",
                               require_images=False, line=5)
    assert "frame number of seq1/frame00001.png (line 4)" in msg


def test_a_listed_image_missing_on_disk_names_its_line(known):
    root, _ = known
    (root / "KingsCollege" / "seq4" / "frame00007.png").unlink()
    msg = raises_dataset_error(root / "KingsCollege" / "dataset_train.txt", read_cambridge, root, "KingsCollege",
                               line=8)
    assert "seq4/frame00007.png" in msg and "not in" in msg
    assert len(read_cambridge(root, "KingsCollege", require_images=False)) == 5


def test_a_camera_far_from_the_others_is_skipped_with_a_warning_and_kept_on_request(tmp_path, caplog):
    """Great Court's seq5/frame00297.png lies 3.4e9 m away in the dataset's files (module docstring)."""
    lines = [f"seq5/frame{n:05d}.png {70 + n} 5.0 1.0 0.5 0.5 0.5 -0.5" for n in range(295, 300)]
    lines[2] = "seq5/frame00297.png 3117382476.41 -137672612.29 -1240777531.79 0.308042 -0.508641 0.232939 0.769503"
    write_scene(tmp_path, "GreatCourt", train=lines)
    with caplog.at_level(logging.WARNING, logger="atloc.data.cambridge"):
        idx = read_cambridge(tmp_path, "GreatCourt")
    assert list(idx.sequences[0].frame_ids) == [295, 296, 298, 299] and idx.dropped == 1
    warned = [r.getMessage() for r in caplog.records]
    assert len(warned) == 1 and "line 6 seq5/frame00297.png" in warned[0] and "max_distance_m=None" in warned[0]
    kept = read_cambridge(tmp_path, "GreatCourt", max_distance_m=None)
    assert len(kept) == 5 and kept.dropped == 0 and kept.sequences[0].poses[2, 0, 3] == pytest.approx(3117382476.41)


def _cli(capsys, *argv):
    rc = atloc.cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_inspect_reads_a_scene_and_exits_2_on_a_bad_line(known, capsys, tmp_path_factory):
    root, truth = known
    rc, out, err = _cli(capsys, "data", "inspect", "--dataset", "cambridge", "--root", str(root), "--json")
    assert rc == 0, err
    s = json.loads(out)
    assert s["dataset"] == "cambridge" and s["frames"] == 5 and s["scene"] == "KingsCollege"
    assert [(q["name"], q["frames"]) for q in s["sequences"]] == [("seq1", 3), ("seq4", 2)]
    rc, out, err = _cli(capsys, "data", "inspect", "--dataset", "cambridge", "--root", str(root), "--focal", "12")
    assert rc == 0 and "fx 12.000" in out
    for extra, named in ((("--max-gap", "1"), "--max-gap applies to --dataset robotcar only"),
                         (("--ground-truth", "sdk"), "--ground-truth sdk")):
        rc, out, err = _cli(capsys, "data", "inspect", "--dataset", "cambridge", "--root", str(root), *extra)
        assert rc == 2 and out == "" and err.count("\n") == 1 and named in err, err
    bad = tmp_path_factory.mktemp("bad")
    folder = write_scene(bad, train=[GOOD, "seq1/frame00002.png 1.0 2.0 3.0 1.0 0.0 0.0"], images=False)
    for line in ("seq1/frame00002.png 1.0 2.0 3.0 1.0 0.0 0.0", "seq1/frame00002.png 1 2 3 1 nan 0 0",
                 "seq1/frame00002.png 1 2 3 7 0 0 0"):
        (folder / "dataset_train.txt").write_text(HEADER_TEXT + f"{GOOD}\n{line}\n")
        rc, out, err = _cli(capsys, "data", "inspect", "--dataset", "cambridge", "--root", str(bad))
        assert rc == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err
        assert f"{folder / 'dataset_train.txt'}:5:" in err, err


def test_the_header_constant_is_the_datasets():
    assert HEADER[1] == "ImageFile, Camera Position [X Y Z W P Q R]" and len(HEADER) == 3
    with pytest.raises(DatasetError, match="ground truth"):
        read_cambridge("/nonexistent", "x", ground_truth="sfm")
