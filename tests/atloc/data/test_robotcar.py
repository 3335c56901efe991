import logging

import numpy as np
import pandas as pd
import pytest

from atloc.data.index import Intrinsics
from atloc.data.robotcar import read_robotcar
from atloc.data.robotcar_camera import CENTRE_INTRINSICS
from atloc.data.robotcar_ins import read_ins
from atloc.data.robotcar_poses import read_timestamps
from atloc.errors import DatasetError
from atloc.geometry import euler_zyx_to_matrix, matrix_to_quat, rotation_error_deg

from tests.helpers import (
    BAD_OFFSET_M, REAL_LOOP_TRAIN, T0, Circle, default_ins, make_ins, raises_dataset_error, write_metadata,
    write_robotcar_scene, write_robotcar_sequence,
)

SEQ_A, SEQ_B = "2014-06-26-08-53-56", "2014-06-26-09-24-58"


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    return rotation_error_deg(matrix_to_quat(Ra), matrix_to_quat(Rb))


# ---------------------------------------------------------------- synthetic scene


def _interp_rows(df: pd.DataFrame, stamps: np.ndarray) -> np.ndarray:
    """Positions at ``stamps`` by np.interp over the given rows: an independent reference."""
    return np.stack([np.interp(stamps, df.timestamp, df[c]) for c in ("northing", "easting", "altitude")], 1)


def test_reads_the_paper_train_split_with_poses_on_the_true_path(robotcar):
    root, stamps = robotcar
    idx = read_robotcar(root, "loop", "train", ground_truth="sdk-good")
    assert [s.name for s in idx.sequences] == [SEQ_A, SEQ_B]
    assert idx.intrinsics == CENTRE_INTRINSICS and idx.kind == "robotcar" and idx.dropped == 0
    circle = Circle()
    for s in idx.sequences:
        np.testing.assert_array_equal(s.frame_ids, stamps[s.name])
        assert s.frame_ids.dtype == np.int64
        assert s.image_paths[3] == root / "loop" / s.name / "stereo" / "centre" / f"{stamps[s.name][3]}.png"
        secs = (s.frame_ids - T0) / 1e6
        # non-GOOD rows are BAD_OFFSET_M off: the error would show if they were used
        assert np.abs(s.poses[:, :3, 3] - circle.position(secs)).max() < 0.01
        assert _angle_deg(s.poses[:, :3, :3], circle.rotation(secs)).max() < 0.05
        np.testing.assert_array_equal(s.poses[:, 3], np.tile([0, 0, 0, 1.0], (len(s), 1)))


def test_default_uses_every_ins_row_as_the_sdk_does(robotcar):
    root, stamps = robotcar
    idx = read_robotcar(root, "loop", "train")
    circle = Circle()
    for s in idx.sequences:
        np.testing.assert_array_equal(s.frame_ids, stamps[s.name])
        rows = pd.read_csv(root / "loop" / s.name / "gps" / "ins.csv")
        np.testing.assert_allclose(s.poses[:, :3, 3], _interp_rows(rows, s.frame_ids), atol=1e-6)
        # frames next to a non-GOOD row are pulled towards its offset position, so not on the true path
        secs = (s.frame_ids - T0) / 1e6
        off = np.abs(s.poses[:, :3, 3] - circle.position(secs)).max()
        assert 0.3 * BAD_OFFSET_M < off <= BAD_OFFSET_M + 0.01


def test_frame_at_an_ins_timestamp_gets_that_row_no_lag(tmp_path):
    circle = Circle()
    ins = default_ins(circle, 2.0)
    good = ins[ins.ins_status == "INS_SOLUTION_GOOD"]
    # images exactly at three GOOD rows and one in between
    rows = good.iloc[[3, 20, 40]]
    image_s = np.sort(np.r_[(rows.timestamp.to_numpy() - T0) / 1e6, 0.5111])
    write_robotcar_sequence(tmp_path / "s" / "a", image_s, ins, images=False)
    seq = read_robotcar(tmp_path, "s", sequences=["a"], require_images=False).sequences[0]
    written = pd.read_csv(tmp_path / "s" / "a" / "gps" / "ins.csv").set_index("timestamp")  # as rounded on disk
    for _, row in written.loc[rows.timestamp].reset_index().iterrows():
        i = int(np.flatnonzero(seq.frame_ids == row.timestamp)[0])
        np.testing.assert_allclose(seq.poses[i, :3, 3], [row.northing, row.easting, row.altitude], atol=1e-9)
        R = euler_zyx_to_matrix(*(np.array([row[c]]) for c in ("roll", "pitch", "yaw")))[0]
        np.testing.assert_allclose(seq.poses[i, :3, :3], R, atol=1e-9)


# ---------------------------------------------------------------- coverage policy


def test_ends_are_extrapolated_within_tolerance_else_dropped(tmp_path, caplog):
    circle = Circle()
    ins = make_ins(circle, np.arange(1.0, 3.0 + 1e-9, 0.02))  # all GOOD, from 1 s to 3 s
    image_s = np.array([-0.5, 0.988, 1.5, 2.5, 3.4, 4.2])  # 1.5 s before, 12 ms before, inside, 0.4 s after, 1.2 s after
    write_robotcar_sequence(tmp_path / "s" / "a", image_s, ins, images=False)
    ins = pd.read_csv(tmp_path / "s" / "a" / "gps" / "ins.csv")  # as rounded on disk
    with caplog.at_level(logging.WARNING, logger="atloc.data.robotcar"):
        seq = read_robotcar(tmp_path, "s", sequences=["a"], require_images=False).sequences[0]
    assert len(seq) == 4 and seq.dropped == 2
    np.testing.assert_array_equal(seq.frame_ids, T0 + np.round(image_s[1:5] * 1e6).astype(np.int64))
    first, last = ins.iloc[0], ins.iloc[-1]
    v0 = np.array([first.velocity_north, first.velocity_east, -first.velocity_down])
    p0 = np.array([first.northing, first.easting, first.altitude])
    np.testing.assert_allclose(seq.poses[0, :3, 3], p0 - 0.012 * v0, atol=1e-6)
    R0 = euler_zyx_to_matrix(*(np.array([first[c]]) for c in ("roll", "pitch", "yaw")))[0]
    np.testing.assert_allclose(seq.poses[0, :3, :3], R0, atol=1e-9)
    v1 = np.array([last.velocity_north, last.velocity_east, -last.velocity_down])
    np.testing.assert_allclose(seq.poses[3, :3, 3], np.array([last.northing, last.easting, last.altitude]) + 0.4 * v1, atol=1e-6)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "2 of 6 frames dropped" in warnings[0].getMessage()
    # a wider tolerance keeps them all
    seq = read_robotcar(tmp_path, "s", sequences=["a"], require_images=False, max_extrapolation_s=2.0).sequences[0]
    assert len(seq) == 6 and seq.dropped == 0


def test_a_bad_stretch_is_followed_by_default_and_dropped_with_good_rows_only(tmp_path):
    circle = Circle()
    times = np.arange(0.0, 12.0 + 1e-9, 0.02)
    bad = (times > 3.0) & (times < 9.0)  # a 6 s stretch of INS_BAD_GPS_AGREEMENT rows: GOOD rows 6 s apart
    write_robotcar_sequence(tmp_path / "s" / "a", np.arange(0.01, 12.0, 0.0625), make_ins(circle, times, bad),
                            images=False)
    stamps = read_timestamps(tmp_path / "s" / "a" / "stereo.timestamps")
    in_gap = ((stamps - T0) / 1e6 > 3.0) & ((stamps - T0) / 1e6 < 9.0)
    rows = pd.read_csv(tmp_path / "s" / "a" / "gps" / "ins.csv")
    # every row (the default): no frame dropped, the poses follow the BAD rows
    seq = read_robotcar(tmp_path, "s", sequences=["a"], require_images=False).sequences[0]
    assert seq.dropped == 0 and len(seq) == len(stamps)
    np.testing.assert_allclose(seq.poses[:, :3, 3], _interp_rows(rows, stamps), atol=1e-6)
    offset = seq.poses[in_gap, :3, 3] - circle.position((stamps[in_gap] - T0) / 1e6)
    np.testing.assert_allclose(offset[5:-5], BAD_OFFSET_M, atol=0.01)
    # GOOD rows only: the frames in the stretch are dropped (the gap is over 5 s)
    seq = read_robotcar(tmp_path, "s", sequences=["a"], require_images=False, ground_truth="sdk-good").sequences[0]
    assert seq.dropped == in_gap.sum() > 0 and len(seq) + seq.dropped == len(stamps)
    np.testing.assert_array_equal(seq.frame_ids, stamps[~in_gap])
    # ... and interpolated across the GOOD rows (not the BAD ones) with a wider gap limit
    seq = read_robotcar(tmp_path, "s", sequences=["a"], require_images=False, ground_truth="sdk-good",
                        max_gap_s=7.0).sequences[0]
    assert seq.dropped == 0 and len(seq) == len(stamps)
    good = rows[rows.ins_status == "INS_SOLUTION_GOOD"]
    np.testing.assert_allclose(seq.poses[:, :3, 3], _interp_rows(good, stamps), atol=1e-6)


def test_no_frame_in_coverage_is_an_error(tmp_path):
    ins = make_ins(Circle(), np.arange(10.0, 11.0, 0.02))
    write_robotcar_sequence(tmp_path / "s" / "a", np.array([0.0, 0.1]), ins, images=False)
    raises_dataset_error(tmp_path / "s" / "a" / "stereo.timestamps", read_robotcar, tmp_path, "s", sequences=["a"],
                         require_images=False)


# ---------------------------------------------------------------- splits, aliases, metadata


def test_split_files_with_comments_and_aliases(tmp_path):
    write_robotcar_scene(tmp_path, "street", sequences=("t1", "t2", "q1"), images=False,
                         split_files={"train": ["t1", "t2"], "test": ["LOOP1"]})
    k = {"fx": 120.0, "fy": 120.0, "cx": 80.0, "cy": 60.0, "width": 160, "height": 120}
    write_metadata(tmp_path / "street", "robotcar", aliases={"LOOP1": "q1", "LOOP2": "t2"}, intrinsics=k)
    train = read_robotcar(tmp_path, "street", "train", require_images=False)
    assert [s.name for s in train.sequences] == ["t1", "t2"] and train.intrinsics == Intrinsics(**k)
    test = read_robotcar(tmp_path, "street", "test", require_images=False)
    assert [s.name for s in test.sequences] == ["q1"]
    assert test.aliases["LOOP1"] == "q1" and test.aliases["FULL1"] == "2014-12-09-13-21-02"
    assert [s.name for s in read_robotcar(tmp_path, "street", sequences=["LOOP2"], require_images=False).sequences] == ["t2"]


def test_paper_split_resolves_dataset_aliases_when_no_split_file(tmp_path):
    # a generated "loop" scene without split files: the paper's test split is LOOP1, LOOP2
    write_robotcar_scene(tmp_path, "loop", sequences=("gen-a", "gen-b"), images=False)
    write_metadata(tmp_path / "loop", "robotcar", aliases={"LOOP1": "gen-b", "LOOP2": "gen-a"})
    idx = read_robotcar(tmp_path, "loop", "test", require_images=False)
    assert [s.name for s in idx.sequences] == ["gen-b", "gen-a"]


def test_missing_split_file_for_a_scene_without_paper_split(tmp_path):
    write_robotcar_scene(tmp_path, "street", sequences=("a",), images=False)
    raises_dataset_error(tmp_path / "street" / "train_split.txt", read_robotcar, tmp_path, "street", require_images=False)


def test_split_naming_an_absent_sequence_and_empty_split(tmp_path):
    write_robotcar_scene(tmp_path, "street", sequences=("a",), images=False,
                         split_files={"train": ["a", "b"], "test": []})
    split = tmp_path / "street" / "train_split.txt"
    assert "b" in raises_dataset_error(split, read_robotcar, tmp_path, "street", require_images=False, line=3)
    raises_dataset_error(tmp_path / "street" / "test_split.txt", read_robotcar, tmp_path, "street", "test", require_images=False)
    msg = raises_dataset_error(tmp_path / "street" / "2014-06-23-15-41-25", read_robotcar, tmp_path, "street",
                               sequences=["LOOP1"], require_images=False)
    assert "LOOP1" in msg


# ---------------------------------------------------------------- bad input, at index construction


def test_missing_image_when_required(robotcar):
    root, stamps = robotcar
    img = root / "loop" / SEQ_B / "stereo" / "centre" / f"{stamps[SEQ_B][5]}.png"
    img.unlink()
    idx = read_robotcar(root, "loop", require_images=False)  # an index needs the pose files only
    assert [len(s) for s in idx.sequences] == [len(stamps[SEQ_A]), len(stamps[SEQ_B])]
    assert img in idx.sequences[1].image_paths
    with pytest.raises(DatasetError, match=str(img)):
        read_robotcar(root, "loop")


def _ins_path(root):
    return root / "loop" / SEQ_A / "gps" / "ins.csv"


def _edit_ins_lines(path, fn):
    lines = path.read_text().splitlines()
    fn(lines)
    path.write_text("\n".join(lines) + "\n")


def test_ins_missing_columns(robotcar):
    root, _ = robotcar
    path = _ins_path(root)
    pd.read_csv(path).drop(columns=["yaw", "velocity_east"]).to_csv(path, index=False)
    msg = raises_dataset_error(path, read_robotcar, root, "loop", line=1)
    assert "yaw" in msg and "velocity_east" in msg


def test_ins_without_good_rows(robotcar):
    root, _ = robotcar
    path = _ins_path(root)
    df = pd.read_csv(path)
    df["ins_status"] = "INS_BAD_GPS_AGREEMENT"
    df.to_csv(path, index=False)
    assert "INS_SOLUTION_GOOD" in raises_dataset_error(path, read_robotcar, root, "loop", ground_truth="sdk-good")
    assert len(read_robotcar(root, "loop")) > 0  # every row is used by default, whatever its status


@pytest.mark.parametrize(
    "edit, line, why",
    [
        (lambda L: L.__setitem__(4, L[4] + ",extra"), 5, "fields"),
        (lambda L: L.__setitem__(6, ",".join(L[6].split(",")[:-1])), 7, "fields"),
        (lambda L: L.__setitem__(8, L[8].replace(L[8].split(",")[5], "north", 1)), 9, "not a number"),
        (lambda L: L.__setitem__(3, L[3].replace(L[3].split(",")[0], "12x4", 1)), 4, "not a number"),
        (lambda L: L.insert(10, ""), 11, "blank"),
        (lambda L: L.__setitem__(12, L[12].replace(L[12].split(",")[-1], "nan")), 13, "NaN"),
        (lambda L: L.__setitem__(20, L[19]), 21, "strictly increasing"),
    ],
)
def test_malformed_ins_rows(robotcar, edit, line, why):
    root, _ = robotcar
    path = _ins_path(root)
    _edit_ins_lines(path, edit)
    assert why in raises_dataset_error(path, read_robotcar, root, "loop", line=line)


def test_nan_in_a_non_good_row(robotcar):
    root, stamps = robotcar
    path = _ins_path(root)
    df = pd.read_csv(path)
    bad = df.index[df.ins_status != "INS_SOLUTION_GOOD"][0]
    df.loc[bad, "yaw"] = np.nan
    df.to_csv(path, index=False)
    idx = read_robotcar(root, "loop", ground_truth="sdk-good")  # a row the policy skips may hold anything
    assert np.isfinite(idx.poses).all() and len(idx) == sum(len(v) for v in stamps.values())
    msg = raises_dataset_error(path, read_robotcar, root, "loop", line=int(bad) + 2)
    assert "NaN" in msg and "--ground-truth sdk-good" in msg


@pytest.mark.parametrize(
    "edit, line, why",
    [
        (lambda L: L.__setitem__(4, L[3]), 5, "strictly increasing"),
        (lambda L: L.__setitem__(6, L[4]), 7, "strictly increasing"),
        (lambda L: L.__setitem__(2, L[2] + " 7"), 3, "fields"),
        (lambda L: L.__setitem__(2, "14037728x 1"), 3, "integer"),
    ],
)
def test_bad_stereo_timestamps(robotcar, edit, line, why):
    root, _ = robotcar
    path = root / "loop" / SEQ_B / "stereo.timestamps"
    _edit_ins_lines(path, edit)
    assert why in raises_dataset_error(path, read_robotcar, root, "loop", line=line)


def test_missing_ins_and_timestamps(robotcar):
    root, _ = robotcar
    _ins_path(root).unlink()
    raises_dataset_error(_ins_path(root), read_robotcar, root, "loop")
    (root / "loop" / SEQ_B / "stereo.timestamps").unlink()
    raises_dataset_error(root / "loop" / SEQ_B / "stereo.timestamps", read_robotcar, root, "loop", sequences=[SEQ_B])


# ---------------------------------------------------------------- the real LOOP files


@pytest.fixture(scope="module")
def real_index(real_robotcar_root):
    return read_robotcar(real_robotcar_root, "loop", "train", require_images=False)


def test_real_frame_counts(real_index, real_robotcar_root):
    assert [s.name for s in real_index.sequences] == list(REAL_LOOP_TRAIN)
    for s in real_index.sequences:
        lines = read_timestamps(real_robotcar_root / "loop" / s.name / "stereo.timestamps")
        assert len(lines) == REAL_LOOP_TRAIN[s.name]
        assert len(s) + s.dropped == len(lines)
        # the default policy keeps every frame of the two training sequences
        assert s.dropped == 0
        np.testing.assert_array_equal(s.frame_ids, lines)


def test_real_trajectory_is_continuous(real_index, real_robotcar_root):
    for s in real_index.sequences:
        ins = read_ins(real_robotcar_root / "loop" / s.name / "gps" / "ins.csv")
        dt = np.diff(s.frame_ids) / 1e6
        v_max = np.linalg.norm(ins.velocities, axis=1).max()
        # The INS positions themselves jump by up to ~0.4 m between 50 Hz rows
        # (GPS corrections) beyond what its speed explains; allow that once.
        ins_step = np.linalg.norm(np.diff(ins.positions, axis=0), axis=1)
        jitter = (ins_step - v_max * np.diff(ins.timestamps) / 1e6).max()
        assert 0 < jitter < 1.0
        step = np.linalg.norm(np.diff(s.poses[:, :3, 3], axis=0), axis=1)
        assert (step <= 1.2 * v_max * dt + jitter).all(), (step / dt).max()
        # and never farther than the INS path between the two image times
        cum = np.r_[0, np.cumsum(ins_step)]
        path = np.interp(s.frame_ids[1:], ins.timestamps, cum) - np.interp(s.frame_ids[:-1], ins.timestamps, cum)
        inside = (s.frame_ids[:-1] >= ins.timestamps[0]) & (s.frame_ids[1:] <= ins.timestamps[-1])
        assert (step[inside] <= path[inside] + 1e-6).all()
        # the angular rate between consecutive GOOD rows bounds the frames' rotation changes
        ins_rate = _angle_deg(ins.rotations[:-1], ins.rotations[1:]) / (np.diff(ins.timestamps) / 1e6)
        turn = _angle_deg(s.poses[:-1, :3, :3], s.poses[1:, :3, :3])
        assert (turn <= 1.2 * ins_rate.max() * dt + 0.01).all()
        assert turn.max() < 5.0  # degrees per frame; a yaw wrap or mis-index would be far larger


def test_real_bad_stretches_stay_near_the_line_between_good_rows(real_robotcar_root):
    """The two policies differ little on the real training logs: the BAD rows lie within a metre of the GOOD line."""
    for name in (SEQ_A, SEQ_B):
        every = read_robotcar(real_robotcar_root, "loop", sequences=[name], require_images=False).sequences[0]
        good = read_robotcar(real_robotcar_root, "loop", sequences=[name], require_images=False,
                             ground_truth="sdk-good").sequences[0]
        np.testing.assert_array_equal(every.frame_ids, good.frame_ids)
        gap = np.linalg.norm(every.poses[:, :3, 3] - good.poses[:, :3, 3], axis=1)
        assert 0.05 < gap.max() < 1.0, gap.max()


def test_real_images_have_the_pose_of_their_own_timestamp(real_index, real_robotcar_root):
    """No one-frame lag: frame i matches an independent interpolation at line i of stereo.timestamps."""
    for s in real_index.sequences:
        stamps = read_timestamps(real_robotcar_root / "loop" / s.name / "stereo.timestamps")
        g = pd.read_csv(real_robotcar_root / "loop" / s.name / "gps" / "ins.csv")  # every row, as the SDK
        inside = (stamps >= g.timestamp.iloc[0]) & (stamps <= g.timestamp.iloc[-1])
        own = _interp_rows(g, stamps)
        err = np.linalg.norm(s.poses[:, :3, 3] - own, axis=1)[inside]
        assert err.max() < 1e-6
        lagged = np.linalg.norm(s.poses[1:, :3, 3] - own[:-1], axis=1)[inside[1:]]
        assert np.median(lagged) > 0.05  # a lag would be visible: the car moves ~0.3 m per frame
    # one sequence's first image is 12 ms before its first INS row: kept, extrapolated
    a = real_index.sequences[0]
    ins = read_ins(real_robotcar_root / "loop" / a.name / "gps" / "ins.csv")
    lead = (ins.timestamps[0] - a.frame_ids[0]) / 1e6
    assert 0.012 < lead < 0.0122
    np.testing.assert_allclose(a.poses[0, :3, 3], ins.positions[0] - lead * ins.velocities[0], atol=1e-9)



