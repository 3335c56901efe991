"""The Rerun recording: a valid .rrd with the expected entities, whose logged cameras see what is in front of them."""

from __future__ import annotations

import subprocess

import cv2
import numpy as np
import pytest

from atloc.cli import main as atloc_main
from views import rerun_view
from views.trajectory import open_dataset_view, open_run_view

from tests.helpers import REAL_SEQ, free_port, ins_heading_enu, logged, rrd_entities


@pytest.fixture(scope="module")
def loop1_rrd(views_runs, tmp_path_factory):
    view = open_run_view(views_runs["atloc"], "LOOP1")
    path = rerun_view.write_recording(view, tmp_path_factory.mktemp("rrd") / "loop1.rrd", progress=False)
    return view, path


EXPECTED = {"/world", "/world/truth", "/world/prediction", "/world/prediction/frames", "/world/camera",
            "/world/camera/image", "/world/camera_pred", "/world/camera_pred/frustum",
            "/world/error", "/errors/position_m", "/errors/rotation_deg", "/attention/row_entropy",
            "/attention/row_max", "/attention/branch_ratio", "/legend", "/legend/colorbar", "/saliency"}


def test_the_file_verifies_and_lists_the_expected_entities(loop1_rrd):
    _, path = loop1_rrd
    verify = subprocess.run(["rerun", "rrd", "verify", str(path)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    assert EXPECTED <= rrd_entities(path)
    from rerun.chunk import RrdReader

    assert RrdReader(path).blueprints(), "no default blueprint in the file"


def test_paths_and_series_hold_the_truth_and_the_prediction_where_they_belong(loop1_rrd, views_runs):
    view, path = loop1_rrd
    from atloc.runs.predictions import read_predictions_csv

    cols = read_predictions_csv(next((views_runs["atloc"] / "predictions").glob("LOOP1_*.csv")))
    truth = np.stack([cols["ty"], cols["tx"], cols["tz"]], 1)  # east, north, up
    pred = np.stack([cols["ty_pred"], cols["tx_pred"], cols["tz_pred"]], 1)
    (strip,) = logged(path, "/world/truth", "LineStrips3D:strips")[0]
    strip = np.array(strip)
    np.testing.assert_allclose(strip - strip[0], truth - truth[0], atol=1e-3)
    pred_strips = [np.array(s) for s in logged(path, "/world/prediction", "LineStrips3D:strips")[0]]
    joined = np.concatenate([pred_strips[0]] + [s[1:] for s in pred_strips[1:]])  # strips meet end to end
    np.testing.assert_allclose(joined - strip[0], pred - truth[0], atol=1e-3)
    cam_t = np.array([r[0] for r in logged(path, "/world/camera", "Transform3D:translation")])
    np.testing.assert_allclose(cam_t - strip[0], truth - truth[0], atol=1e-3)
    pred_t = np.array([r[0] for r in logged(path, "/world/camera_pred", "Transform3D:translation")])
    np.testing.assert_allclose(pred_t - strip[0], pred - truth[0], atol=1e-3)
    err = np.array([r[0] for r in logged(path, "/errors/position_m", "Scalars:scalars")])
    np.testing.assert_allclose(err, cols["t_error_m"], rtol=1e-6)
    rot = np.array([r[0] for r in logged(path, "/errors/rotation_deg", "Scalars:scalars")])
    np.testing.assert_allclose(rot, cols["r_error_deg"], rtol=1e-6)
    # the prediction's colours follow its error: the largest error gets the top colour of the scale
    colours = np.array(logged(path, "/world/prediction/frames", "Points3D:colors")[0], dtype=np.uint32)
    scale = view.error_scale()
    top = scale.colors(np.array([scale.vmax * 10]))[0]
    packed = (int(top[0]) << 24) | (int(top[1]) << 16) | (int(top[2]) << 8) | 255
    assert colours[np.argmax(cols["t_error_m"])] == packed or cols["t_error_m"].max() < scale.vmax


def test_a_point_ahead_of_the_car_projects_inside_the_logged_pinhole(loop1_rrd, tiny_street):
    """Read the camera back from the file: Transform3D (mat3x3 column-major) + Pinhole; project a point
    10 m ahead along the heading the INS log records (independent of views.frames)."""
    view, path = loop1_rrd
    mats = [np.array(r[0], np.float64).reshape(3, 3, order="F") for r in
            logged(path, "/world/camera", "Transform3D:mat3x3")]
    trans = [np.array(r[0], np.float64) for r in logged(path, "/world/camera", "Transform3D:translation")]
    (K_flat,) = logged(path, "/world/camera/image", "Pinhole:image_from_camera")[0]
    K = np.array(K_flat, np.float64).reshape(3, 3, order="F")
    (res,) = logged(path, "/world/camera/image", "Pinhole:resolution")[0]
    (xyz,) = logged(path, "/world/camera/image", "Pinhole:camera_xyz")[0]
    assert list(xyz) == [3, 2, 5]  # Rerun's ViewDir codes for Right, Down, Forward (RDF)
    w, h = res
    # the pinhole describes the images logged under it: the network's 32x32 centre crop of the 64x48 frames
    first = cv2.imdecode(np.frombuffer(bytes(logged(path, "/world/camera/image", "EncodedImage:blob")[0][0]),
                                       np.uint8), cv2.IMREAD_COLOR)
    assert first.shape[:2] == (h, w) == (32, 32)
    assert K[0, 2] == pytest.approx(view.intrinsics.cx) and K[0, 2] < 20  # cx of the crop, not of the frame
    folder = tiny_street / "street" / view.name
    heading = ins_heading_enu(folder, view.frame_ids)
    for R, t, hdg in zip(mats, trans, heading):
        ahead = t + 10.0 * hdg
        cam = R.T @ (ahead - t)
        assert cam[2] > 9.0, cam  # in front, along the optical axis
        u, v = (K @ cam)[:2] / cam[2]
        assert 0 <= u <= w and 0 <= v <= h, (u, v)
        assert abs(u - w / 2) < 0.1 * w  # straight ahead: the middle column
        # a point to the right of the car (heading turned clockwise seen from above) lands right of centre
        right = t + 10.0 * hdg + 3.0 * np.array([hdg[1], -hdg[0], 0.0])
        cam_r = R.T @ (right - t)
        assert (K @ cam_r)[0] / cam_r[2] > u


def test_images_are_logged_every_kth_frame(views_runs, tmp_path):
    view = open_run_view(views_runs["atloc"], "LOOP1")
    path = rerun_view.write_recording(view, tmp_path / "k.rrd", image_every=5, progress=False)
    assert len(logged(path, "/world/camera/image", "EncodedImage:blob")) == len(range(0, len(view), 5))
    saliency = logged(path, "/saliency", "EncodedImage:blob")
    assert len(saliency) == len([i for i in range(0, len(view), 5) if i % 2 == 0])  # cached for even frames
    # drawn as the app draws it (explain.render.saliency_panels): the map at 256 px over its colour bar, in a
    # 2D space of its own (under the crop's 32x32 pinhole the viewer would show only its corner)
    first = cv2.imdecode(np.frombuffer(bytes(saliency[0][0]), np.uint8), cv2.IMREAD_COLOR)
    assert first.shape[1] == 256 and first.shape[0] > 256
    assert not any(e.startswith("/world/camera/image/") for e in rrd_entities(path))
    assert rerun_view.default_image_every(35_000) == 35 and rerun_view.default_image_every(200) == 1


def test_colour_runs_rejoin_to_the_path():
    pts = np.arange(21, dtype=float)[:, None] * [1.0, 0.0, 0.0]
    levels = np.array([0] * 5 + [3] * 6 + [1] * 10)
    runs = rerun_view.colour_runs(pts, levels)
    assert [k for _, k in runs] == [0, 3, 1]
    np.testing.assert_array_equal(np.concatenate([runs[0][0]] + [p[1:] for p, _ in runs[1:]]), pts)


def test_cli_writes_run_views_by_default(views_runs, capsys):
    run = views_runs["atloc-basic"]
    assert atloc_main(["view", "rerun", str(run), "--seq", "LOOP2", "--no-progress"]) == 0
    out = capsys.readouterr().out
    written = list((run / "views").glob("LOOP2_*.rrd"))
    assert len(written) == 1 and f"rerun {written[0]}" in out
    ents = rrd_entities(written[0])
    assert "/world/prediction" in ents and "/attention/row_max" not in ents  # atloc-basic: no explain cache


def test_ground_truth_alone_on_the_real_loop(real_loop, tmp_path):
    out = tmp_path / "real.rrd"
    assert atloc_main(["view", "rerun", "--dataset", "robotcar", "--root", str(real_loop), "--seq", REAL_SEQ,
                       "--save", str(out), "--no-progress"]) == 0
    ents = rrd_entities(out)
    assert {"/world/truth", "/world/camera", "/world/camera/image"} <= ents
    assert not ents & {"/world/prediction", "/errors/position_m"}
    (strip,) = logged(out, "/world/truth", "LineStrips3D:strips")[0]
    view = open_dataset_view("robotcar", real_loop, REAL_SEQ)
    np.testing.assert_allclose(np.array(strip), view.truth[:, :3, 3], atol=1e-3)


def test_bad_input_is_one_line_with_exit_2(views_runs, tmp_path, capsys):
    import socket

    cases = [
        (["view", "rerun"], "give a run directory"),
        (["view", "rerun", str(views_runs["atloc"]), "--seq", "LOOP1", "LOOP2", "--save", str(tmp_path / "x.rrd")],
         "--save names one file"),
        (["view", "rerun", str(views_runs["atloc"]), "--seq", "LOOP9"], "LOOP9"),
        (["view", "rerun", str(views_runs["atloc"]), "--seq", "PROBE_STATIC"],
         f"atloc eval {views_runs['atloc']} --seq PROBE_STATIC"),
    ]
    port = free_port()
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", port))
        busy.listen()
        cases.append((["view", "rerun", str(views_runs["atloc"]), "--serve", "--port", str(port)],
                      f"port {port} on 127.0.0.1 is in use; choose another with --port"))
        for argv, expected in cases:
            assert atloc_main(argv) == 2, argv
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and expected in err, err
