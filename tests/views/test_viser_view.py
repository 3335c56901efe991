"""The viser scene: a server on 127.0.0.1 that answers, holds the scene, follows its slider and stops cleanly."""

from __future__ import annotations

import socket
import time
import urllib.request

import numpy as np
import psutil
import pytest

from atloc.cli import main as atloc_main
from atloc.errors import AtLocError
from views import frames as fr
from atloc.ports import port_free
from views import viser_scene, viser_view

from tests.helpers import REAL_SEQ, free_port


def listening_addresses(port: int) -> set[str]:
    """Local addresses this process listens on at ``port``."""
    conns = psutil.Process().net_connections(kind="tcp")
    return {c.laddr.ip for c in conns if c.status == psutil.CONN_LISTEN and c.laddr.port == port}


def wait_free(host: str, port: int, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if port_free(host, port):
            return True
        time.sleep(0.1)
    return False


def pose_of(handle) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(handle.position, np.float64), np.asarray(handle.wxyz, np.float64)


def same_rotation(q1, q2) -> bool:
    return abs(abs(float(np.dot(q1, q2))) - 1.0) < 1e-5


@pytest.fixture
def scene(views_runs):
    port = free_port()
    sc = viser_view.main([views_runs["atloc"]], seq="LOOP1", port=port, block=False)
    yield sc, port
    sc.stop()


def test_the_server_answers_on_127_0_0_1_only(scene):
    sc, port = scene
    assert sc.server.get_host() == "127.0.0.1" and sc.server.get_port() == port
    assert listening_addresses(port) == {"127.0.0.1"}
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read(2000).lower()


def test_the_scene_holds_both_paths_cameras_and_the_highlighted_frame(scene):
    sc, _ = scene
    view = sc.view
    for name in ("/truth/path", "/prediction/path", "/current/truth", "/current/prediction", "/current/error"):
        assert sc.node(name) is not None, name
    cams = [i for i in range(len(view)) if sc.node(f"/cameras/{i}") is not None]
    assert cams == list(range(len(view)))  # 12 frames, fewer than the default 100 frustums
    # the truth path's segments run through the ground-truth positions, the predicted one through the prediction
    truth_pts = np.asarray(sc.node("/truth/path").points)
    np.testing.assert_allclose(truth_pts[:, 0], view.truth[:-1, :3, 3], atol=1e-4)
    pred_pts = np.asarray(sc.node("/prediction/path").points)
    np.testing.assert_allclose(pred_pts[:, 1], view.prediction[1:, :3, 3], atol=1e-4)
    colours = np.asarray(sc.node("/prediction/path").colors)
    worst = int(np.argmax(np.maximum(view.t_error_m[:-1], view.t_error_m[1:])))
    np.testing.assert_array_equal(colours[worst, 0], view.error_scale().colors(
        np.array([max(view.t_error_m[worst], view.t_error_m[worst + 1])]))[0])
    # the thumbnail on a frustum is that frame's image
    np.testing.assert_array_equal(sc.node("/cameras/3").image, view.images(np.array([3]))[0])


def test_the_slider_moves_the_highlighted_cameras_to_its_frame(scene):
    sc, _ = scene
    view = sc.view
    for k in (5, 0, len(view) - 1):
        sc.slider.value = k  # as a browser would
        t, q = pose_of(sc.node("/current/truth"))
        np.testing.assert_allclose(t, view.truth[k, :3, 3], atol=1e-5)
        assert same_rotation(q, fr.rotation_wxyz(view.truth[k]))
        t, q = pose_of(sc.node("/current/prediction"))
        np.testing.assert_allclose(t, view.prediction[k, :3, 3], atol=1e-5)
        assert same_rotation(q, fr.rotation_wxyz(view.prediction[k]))
        np.testing.assert_allclose(np.asarray(sc.node("/current/error").points)[0],
                                   [view.truth[k, :3, 3], view.prediction[k, :3, 3]], atol=1e-4)
        assert f"frame {k} of {len(view)}" in sc.info.content and f"{view.t_error_m[k]:.2f} m" in sc.info.content
        np.testing.assert_array_equal(sc.image.image, view.images(np.array([k]))[0])


def test_a_second_run_and_another_sequence(scene, views_runs):
    sc, _ = scene
    assert list(sc.sources) == ["atloc", "atloc-basic"]  # the run beside it is offered
    sc.compare_toggle.value = True
    other = sc.compare
    assert other is not None and other.model == "atloc-basic" and sc.node("/compare/path") is not None
    sc.slider.value = 4
    t, _ = pose_of(sc.node("/current/compare"))
    np.testing.assert_allclose(t, other.prediction[4, :3, 3], atol=1e-5)
    assert "second run (atloc-basic)" in sc.info.content
    assert sc.seq_choice.value == sc.view.label and len(sc.seq_choice.options) == 2  # by label: LOOP1 (<folder>)
    sc.seq_choice.value = next(o for o in sc.seq_choice.options if o.startswith("LOOP2 ("))
    assert sc.view.label.startswith("LOOP2") and sc.frame == 0 and sc.compare.label.startswith("LOOP2")
    sc.run_choice.value = "atloc-basic"
    assert sc.view.model == "atloc-basic" and sc.view.label.startswith("LOOP2")
    assert sc.compare_choice.options == ("atloc",) and sc.compare.model == "atloc"
    sc.compare_toggle.value = False
    assert sc.compare is None and sc.node("/compare/path") is None


def test_it_stops_and_frees_the_port(views_runs):
    port = free_port()
    sc = viser_view.main([views_runs["atloc"]], seq="LOOP1", port=port, block=False)
    assert not port_free("127.0.0.1", port)
    sc.stop()
    assert wait_free("127.0.0.1", port)


def test_a_port_in_use_is_named(views_runs, capsys):
    port = free_port()
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", port))
        busy.listen()
        with pytest.raises(AtLocError, match=f"port {port} on 127.0.0.1 is in use; choose another with --port"):
            viser_view.main([views_runs["atloc"]], seq="LOOP1", port=port, block=False)
        assert atloc_main(["view", "viser", str(views_runs["atloc"]), "--port", str(port)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"port {port}" in err and "--port" in err


def test_bad_runs_and_sequences_fail_before_a_server_starts(views_runs, tmp_path, capsys):
    port = free_port()
    empty = tmp_path / "no-predictions"
    from tests.helpers import link_copy
    import shutil

    link_copy(views_runs["atloc"], empty)
    shutil.rmtree(empty / "predictions")
    for argv, expected in ((["view", "viser", str(empty), "--port", str(port)], f"atloc eval {empty}"),
                           (["view", "viser", str(views_runs["atloc"]), "--seq", "LOOP9", "--port", str(port)],
                            "LOOP9"),
                           (["view", "viser", "--port", str(port)], "give run directories")):
        assert atloc_main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err, err
        assert port_free("127.0.0.1", port)


def test_ground_truth_alone_on_the_real_loop(real_loop):
    port = free_port()
    sc = viser_view.main(dataset="robotcar", root=real_loop, seq=REAL_SEQ, port=port, block=False)
    try:
        assert sc.node("/truth/path") is not None and sc.node("/prediction/path") is None
        assert sum(sc.node(f"/cameras/{i}") is not None for i in range(len(sc.view))) == viser_scene.DEFAULT_CAMERAS
        sc.slider.value = 1000
        np.testing.assert_allclose(pose_of(sc.node("/current/truth"))[0], sc.view.truth[1000, :3, 3], atol=1e-4)
        assert set(sc.seq_choice.options) == {"2014-06-26-08-53-56", "2014-06-26-09-24-58"}
    finally:
        sc.stop()
