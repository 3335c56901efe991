import numpy as np
import pytest

from atloc.data.index import Intrinsics
from atloc.data.sevenscenes import load_image, read_sevenscenes, sequence_folder
from atloc.errors import DatasetError

from tests.helpers import raises_dataset_error, write_metadata, write_pose_txt, write_sevenscenes_scene


def test_train_and_test_splits(sevenscenes):
    root, poses = sevenscenes
    idx = read_sevenscenes(root, "chess", "train")
    assert [s.name for s in idx.sequences] == ["seq-01", "seq-02"]
    assert len(idx) == 7 and idx.kind == "7scenes" and idx.split == "train" and idx.dropped == 0
    s1 = idx.sequences[0]
    np.testing.assert_array_equal(s1.frame_ids, [0, 1, 2, 3])
    assert s1.frame_ids.dtype == np.int64
    np.testing.assert_allclose(s1.poses, poses["seq-01"], atol=1e-6)
    assert s1.image_paths[2] == root / "chess" / "seq-01" / "frame-000002.color.png"
    assert idx.intrinsics == Intrinsics(525.0, 525.0, 320.0, 240.0, 640, 480)
    test = read_sevenscenes(root, "chess", "test", focal=585.0)
    assert [s.name for s in test.sequences] == ["seq-03"] and test.intrinsics.fx == 585.0


def test_named_sequences_instead_of_the_split(sevenscenes):
    root, _ = sevenscenes
    for names in (["seq-03"], ["3"], ["sequence3"]):
        assert [s.name for s in read_sevenscenes(root, "chess", sequences=names).sequences] == ["seq-03"]
    assert sequence_folder("seq-12") == "seq-12" and sequence_folder("other") == "other"


def test_metadata_intrinsics_and_aliases(sevenscenes):
    root, _ = sevenscenes
    k = {"fx": 100.0, "fy": 101.0, "cx": 40.0, "cy": 30.0, "width": 80, "height": 60}
    write_metadata(root / "chess", "7scenes", aliases={"PROBE": "seq-02"}, intrinsics=k)
    idx = read_sevenscenes(root, "chess", sequences=["PROBE"])
    assert [s.name for s in idx.sequences] == ["seq-02"]
    assert idx.intrinsics == Intrinsics(**k) and idx.aliases == {"PROBE": "seq-02"}
    assert idx.metadata["generator"] == {"by": "tests"}


def test_metadata_of_another_format_is_refused(sevenscenes):
    root, _ = sevenscenes
    write_metadata(root / "chess", "robotcar")
    raises_dataset_error(root / "chess" / "atloc_dataset.json", read_sevenscenes, root, "chess")


def test_official_split_when_split_files_are_absent(tmp_path):
    write_sevenscenes_scene(tmp_path, "heads", frames={1: 2, 2: 3}, train=None, test=None, images=False)
    assert [s.name for s in read_sevenscenes(tmp_path, "heads", "train", require_images=False).sequences] == ["seq-02"]
    assert [s.name for s in read_sevenscenes(tmp_path, "heads", "test", require_images=False).sequences] == ["seq-01"]
    write_sevenscenes_scene(tmp_path, "mine", frames={1: 2}, train=None, test=None, images=False)
    raises_dataset_error(tmp_path / "mine" / "TrainSplit.txt", read_sevenscenes, tmp_path, "mine", require_images=False)


def test_load_image_is_rgb(sevenscenes):
    root, _ = sevenscenes
    img = load_image(root / "chess" / "seq-02" / "frame-000001.color.png")
    assert img.shape == (6, 8, 3) and img.dtype == np.uint8
    assert tuple(img[0, 0]) == (200, 20, 1)


def test_corrupt_and_missing_png(sevenscenes):
    root, _ = sevenscenes
    bad = root / "chess" / "seq-01" / "frame-000000.color.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    raises_dataset_error(bad, load_image, bad)
    raises_dataset_error(root / "nope.png", load_image, root / "nope.png")


# ---------------------------------------------------------------- bad input, at index construction


def test_missing_image(sevenscenes):
    root, _ = sevenscenes
    img = root / "chess" / "seq-02" / "frame-000001.color.png"
    img.unlink()
    raises_dataset_error(img, read_sevenscenes, root, "chess")
    assert len(read_sevenscenes(root, "chess", require_images=False)) == 7


def test_missing_pose_file(sevenscenes):
    root, _ = sevenscenes
    pose = root / "chess" / "seq-01" / "frame-000002.pose.txt"
    pose.unlink()
    raises_dataset_error(pose, read_sevenscenes, root, "chess", require_images=False)


@pytest.mark.parametrize(
    "edit, why",
    [
        (lambda T: T.__setitem__((0, 1), np.nan), "NaN"),
        (lambda T: T.__setitem__((1, 3), np.inf), "inf"),
        (lambda T: T.__setitem__((slice(0, 3), 0), T[:3, 0] * 1.01), "orthonormal"),
        (lambda T: T.__setitem__((slice(0, 3), 2), -T[:3, 2]), "determinant"),
        (lambda T: T.__setitem__((3, 0), 0.5), "last row"),
    ],
)
def test_bad_pose_values(sevenscenes, edit, why):
    root, poses = sevenscenes
    T = poses["seq-02"][2].copy()
    edit(T)
    path = root / "chess" / "seq-02" / "frame-000002.pose.txt"
    write_pose_txt(path, T)
    assert why in raises_dataset_error(path, read_sevenscenes, root, "chess")


def test_rotation_within_tolerance_is_accepted(sevenscenes):
    root, poses = sevenscenes
    T = poses["seq-02"][2].copy()
    T[:3, 0] *= 1 + 2e-4  # |R^T R - I| ~ 4e-4 < 1e-3
    write_pose_txt(root / "chess" / "seq-02" / "frame-000002.pose.txt", T)
    idx = read_sevenscenes(root, "chess")
    seq = next(s for s in idx.sequences if s.name == "seq-02")
    np.testing.assert_allclose(seq.poses[2], T, atol=1e-9)  # accepted as written, not re-orthonormalised


@pytest.mark.parametrize(
    "text, line",
    [
        ("1 0 0 0\n0 1 0 0\n0 0 1\n0 0 0 1\n", 3),
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 zero 1\n", 4),
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n", None),
    ],
)
def test_malformed_pose_file(sevenscenes, text, line):
    root, _ = sevenscenes
    path = root / "chess" / "seq-01" / "frame-000001.pose.txt"
    path.write_text(text)
    raises_dataset_error(path, read_sevenscenes, root, "chess", line=line)


def test_split_naming_an_absent_sequence(sevenscenes):
    root, _ = sevenscenes
    split = root / "chess" / "TrainSplit.txt"
    split.write_text("sequence1\n\nsequence7\n")
    msg = raises_dataset_error(split, read_sevenscenes, root, "chess", line=3)
    assert "seq-07" in msg
    raises_dataset_error(root / "chess" / "seq-09", read_sevenscenes, root, "chess", sequences=["seq-09"])


def test_empty_and_malformed_split(sevenscenes):
    root, _ = sevenscenes
    split = root / "chess" / "TestSplit.txt"
    split.write_text("\n\n")
    raises_dataset_error(split, read_sevenscenes, root, "chess", "test")
    split.write_text("sequence3\nseq three\n")
    raises_dataset_error(split, read_sevenscenes, root, "chess", "test", line=2)
    split.write_text("sequence3\nsequence3\n")
    raises_dataset_error(split, read_sevenscenes, root, "chess", "test", line=2)


def test_missing_scene_and_bad_split_name(sevenscenes):
    root, _ = sevenscenes
    raises_dataset_error(root / "kitchen", read_sevenscenes, root, "kitchen")
    with pytest.raises(DatasetError, match="split"):
        read_sevenscenes(root, "chess", "val")


def test_empty_sequence_folder(sevenscenes):
    root, _ = sevenscenes
    (root / "chess" / "seq-04").mkdir()
    raises_dataset_error(root / "chess" / "seq-04", read_sevenscenes, root, "chess", sequences=["seq-04"])
