"""What the viewers show, loaded from a run or from a dataset alone (views.trajectory)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from atloc.errors import AtLocError
from atloc.runs.predictions import read_predictions_csv
from atloc.runs import open_run
from views import frames as fr
from views.trajectory import open_dataset_view, open_run_view, predicted_sequences, strided_rows

from tests.helpers import REAL_SEQ, ins_heading_enu, link_copy


def csv_of(run, stem_prefix):
    path = next((run / "predictions").glob(f"{stem_prefix}_*.csv"))
    return read_predictions_csv(path)


def test_run_view_holds_truth_prediction_and_errors_of_the_predictions_csv(views_runs):
    view = open_run_view(views_runs["atloc"], "LOOP1")
    cols = csv_of(views_runs["atloc"], "LOOP1")
    n = len(cols["tx"])
    assert len(view) == n and view.kind == "robotcar" and view.model == "atloc"
    np.testing.assert_array_equal(view.frame_ids, cols["timestamp"].astype(np.int64))
    # display positions are (easting, northing, altitude) of the CSV, minus one origin for both paths
    truth = np.stack([cols["ty"], cols["tx"], cols["tz"]], 1)
    pred = np.stack([cols["ty_pred"], cols["tx_pred"], cols["tz_pred"]], 1)
    np.testing.assert_allclose(view.truth[:, :3, 3] + view.origin, truth, atol=1e-5)
    np.testing.assert_allclose(view.prediction[:, :3, 3] + view.origin, pred, atol=1e-5)
    assert np.abs(view.truth[0, :3, 3]).max() < 1.0  # the origin is the first frame (whole metres)
    np.testing.assert_array_equal(view.t_error_m, cols["t_error_m"])
    np.testing.assert_array_equal(view.r_error_deg, cols["r_error_deg"])
    # the explain cache held the features (attention summaries) and saliency of every other frame
    assert set(view.attention) == {"row_entropy", "row_max", "branch_ratio"}
    assert view.saliency_name == "gradxinput_t_norm"
    over, held = view.saliency(np.arange(n))
    np.testing.assert_array_equal(held, np.arange(n) % 2 == 0)
    images = view.images(np.array([0, 3]))
    assert images.shape == (2, 32, 32, 3) and images.dtype == np.uint8
    # the saliency is drawn as the app and explain.saliency draw it: the same function, at the display size
    from explain.cache import open_sequence
    from explain.render import Display, saliency_panels
    from explain.saliency import sequence_saliency

    ref = open_sequence(open_run(views_runs["atloc"]), "LOOP1")
    kept = np.arange(n)[held]
    np.testing.assert_array_equal(over, saliency_panels(view.images(kept), sequence_saliency(ref, frames=kept),
                                                        Display(), with_image=False))
    assert over.shape[:3] == (held.sum(), over.shape[1], 256) and over.shape[1] > 256
    assert (view.intrinsics.width, view.intrinsics.height) == (32, 32)


def test_the_camera_looks_along_the_direction_of_travel_on_the_generated_street(views_runs, tiny_street):
    view = open_run_view(views_runs["atloc"], "LOOP2", images=False)
    p = view.truth[:, :3, 3]
    step = np.diff(p, axis=0)
    cos = np.einsum("ij,ij->i", fr.viewing_direction(view.truth)[:-1], step) / np.linalg.norm(step, axis=1)
    # 12 frames per lap, so each chord cuts a corner of the loop by up to ~40 degrees
    assert (cos > 0.7).all() and np.median(cos) > 0.9, cos
    # and along the heading the INS log itself records (yaw from north towards east)
    folder = tiny_street / "street" / view.name
    heading = ins_heading_enu(folder, view.frame_ids)
    forward = fr.viewing_direction(view.truth)
    flat = forward[:, :2] / np.linalg.norm(forward[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(flat, heading[:, :2], atol=1e-3)


def test_predicted_sequences_are_those_with_a_csv(views_runs):
    from atloc.runs import open_run

    names = predicted_sequences(open_run(views_runs["atloc"], load_model=False))
    assert len(names) == 2 and all(not n.startswith("LOOP") for n in names)  # folder names, from the stems


def test_a_run_without_predictions_says_to_run_atloc_eval(views_runs, tmp_path):
    run = link_copy(views_runs["atloc"], tmp_path / "run")
    shutil.rmtree(run / "predictions")
    with pytest.raises(AtLocError) as info:
        open_run_view(run, "LOOP1")
    msg = str(info.value)
    assert "\n" not in msg and f"atloc eval {run} --seq LOOP1" in msg and "predictions" in msg


def test_a_stale_predictions_csv_is_refused(views_runs, tmp_path):
    run = link_copy(views_runs["atloc"], tmp_path / "run")
    csv = next((run / "predictions").glob("LOOP1_*.csv"))
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:-2]) + "\n")  # two frames short
    with pytest.raises(AtLocError, match=r"frames .* write it again with `atloc eval"):
        open_run_view(run, "LOOP1")


def test_an_unknown_sequence_lists_those_there_are(views_runs):
    with pytest.raises(AtLocError) as info:
        open_run_view(views_runs["atloc"], "LOOP7")
    msg = str(info.value)
    assert "'LOOP7'" in msg and "LOOP1" in msg and "LOOP2" in msg and "PROBE_STATIC" in msg


def test_ground_truth_alone_from_the_generated_street(tiny_street):
    view = open_dataset_view("robotcar", tiny_street, "LOOP1", scene="street")
    assert view.prediction is None and view.t_error_m is None and view.model is None and view.has_images
    img = view.images(np.array([0]))
    assert img.shape[1:] == (view.intrinsics.height, view.intrinsics.width, 3)
    with pytest.raises(AtLocError) as info:
        open_dataset_view("robotcar", tiny_street, "nowhere", scene="street")
    assert "LOOP1" in str(info.value) and "PROBE_LIGHT" in str(info.value)


def test_ground_truth_alone_on_the_real_loop(real_loop):
    view = open_dataset_view("robotcar", real_loop, REAL_SEQ)
    assert len(view) == 3040 and view.prediction is None and not view.has_images  # pose files only
    p = view.truth[:, :3, 3]
    step = np.diff(p, axis=0)
    moving = np.linalg.norm(step, axis=1) > 0.2
    cos = np.einsum("ij,ij->i", fr.viewing_direction(view.truth)[:-1][moving], step[moving]) / \
        np.linalg.norm(step[moving], axis=1)
    assert moving.sum() > 2000 and np.median(cos) > 0.99 and (cos > 0.9).mean() > 0.97
    heading = ins_heading_enu(real_loop / REAL_SEQ, view.frame_ids)
    fwd = fr.viewing_direction(view.truth)
    assert np.median(np.einsum("ij,ij->i", fwd[:, :2] / np.linalg.norm(fwd[:, :2], axis=1, keepdims=True),
                               heading[:, :2])) > 0.999
    # the route is about a kilometre across, east-north-up from the first frame
    assert 300 < view.extent < 3000 and np.abs(view.truth[0, :3, 3]).max() < 1.0
    with pytest.raises(AtLocError, match="2014-06-26-09-24-58"):
        open_dataset_view("robotcar", real_loop, "LOOP1")


def test_strides():
    assert strided_rows(10, 4).tolist() == [0, 3, 6, 9] and strided_rows(3, 10).tolist() == [0, 1, 2]
