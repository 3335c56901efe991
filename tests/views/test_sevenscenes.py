"""Ground truth alone from a 7-Scenes folder: cameras shown in the dataset's own frame, with thumbnails."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from atloc.data.synth.writers import format_pose_txt
from views import frames as fr
from views import rerun_view, viser_scene, viser_view
from views.trajectory import open_dataset_view

from tests.helpers import free_port, logged, rrd_entities


@pytest.fixture
def chess(tmp_path):
    """``chess/seq-01``: 6 frames walking along +z of a KinectFusion-style world (y down), turning slowly."""
    seq = tmp_path / "chess" / "seq-01"
    seq.mkdir(parents=True)
    (tmp_path / "chess" / "TestSplit.txt").write_text("sequence1\n")
    poses = []
    for i in range(6):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("y", 0.1 * i).as_matrix()  # about the (down) y axis: stays upright
        T[:3, 3] = [0.05 * i, 0.0, 0.3 * i]
        poses.append(T)
        (seq / f"frame-{i:06d}.pose.txt").write_text(format_pose_txt(T))
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, : 10 * (i + 1)] = (200, 30, 30)  # RGB, a red band that grows with the frame
        cv2.imwrite(str(seq / f"frame-{i:06d}.color.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return tmp_path, np.stack(poses)


def test_the_dataset_frame_is_kept_and_up_is_minus_y(chess):
    root, poses = chess
    view = open_dataset_view("7scenes", root, "seq-01", scene="chess")
    np.testing.assert_allclose(view.truth, poses, atol=1e-6)  # no origin shift, no axis change
    assert fr.up_name(view.up) == "-y" and view.prediction is None
    img = view.images(np.array([0, 5]))
    assert img.shape == (2, 120, 160, 3) and (view.intrinsics.width, view.intrinsics.height) == (160, 120)
    assert img[0, 60, 5].tolist() == pytest.approx([200, 30, 30], abs=3) and img[0, 60, 150].max() < 5
    with pytest.raises(Exception, match="seq-01"):
        open_dataset_view("7scenes", root, "seq-09", scene="chess")


def test_rerun_recording_of_7scenes(chess, tmp_path):
    root, poses = chess
    view = open_dataset_view("7scenes", root, "seq-01", scene="chess")
    path = rerun_view.write_recording(view, tmp_path / "chess.rrd", progress=False)
    assert {"/world", "/world/truth", "/world/camera", "/world/camera/image"} <= rrd_entities(path)
    (xyz,) = logged(path, "/world", "ViewCoordinates:xyz")[0]
    assert list(xyz) == [3, 2, 5]  # RIGHT_HAND_Y_DOWN: right, down, forward
    mats = [np.array(r[0]).reshape(3, 3, order="F") for r in logged(path, "/world/camera", "Transform3D:mat3x3")]
    np.testing.assert_allclose(np.stack(mats), poses[:, :3, :3], atol=1e-6)
    assert len(logged(path, "/world/camera/image", "EncodedImage:blob")) == 6
    # the first camera sits at the origin looking along +z: a point ahead and to the right lands right of centre
    (K_flat,) = logged(path, "/world/camera/image", "Pinhole:image_from_camera")[0]
    K = np.array(K_flat).reshape(3, 3, order="F")
    u, v, w = K @ (mats[0].T @ np.array([0.2, 0.0, 2.0]))
    assert u / w > K[0, 2] and v / w == pytest.approx(K[1, 2])


def test_viser_scene_of_7scenes(chess):
    root, poses = chess
    sc = viser_view.main(dataset="7scenes", root=root, scene="chess", seq="seq-01", port=free_port(), block=False)
    try:
        assert sc.node("/truth/path") is not None and sc.node("/prediction/path") is None
        thumb = sc.node("/cameras/2").image  # the frame's image, shrunk to a thumbnail
        assert thumb.shape == (72, 96, 3)
        np.testing.assert_array_equal(thumb, viser_scene._thumbnail(sc.view.images(np.array([2]))[0]))
        np.testing.assert_array_equal(sc.node("/current/truth").image, sc.view.images(np.array([0]))[0])
        sc.slider.value = 4
        np.testing.assert_allclose(np.asarray(sc.node("/current/truth").position), poses[4, :3, 3], atol=1e-6)
        assert "ground truth" in sc.info.content and "frame 4 of 6" in sc.info.content
    finally:
        sc.stop()
