"""The RobotCar ground truths: ``release`` against an independent model of what the release ran, and the three
policies' training statistics on the real LOOP files against the reference files that were published."""

import bisect
import csv
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from atloc.data.robotcar import read_robotcar
from atloc.data.robotcar_ins import MAX_GAP_S, read_ins
from atloc.data.robotcar_poses import GROUND_TRUTHS, read_timestamps
from atloc.errors import DatasetError

from tests.helpers import REAL_LOOP_TRAIN, T0, Circle, make_ins, write_robotcar_sequence

GOOD = "INS_SOLUTION_GOOD"


# ---------------------------------------------------------------- an independent model of the release


def fork_ins_poses(ins_csv: Path, image_ts: list[int]) -> np.ndarray:
    """What the AtLoc release got from ``interpolate_ins_poses(ins_csv, image_ts, image_ts[0])``.

    Written here from the behaviour of ``python/interpolate_poses.py`` of
    samarth-robo/robotcar-dataset-sdk, the fork the release's README pins,
    run under Python 2.7 + numpy: GOOD rows only, read up to the first at or
    after the latest requested timestamp; ``bisect`` for the row after each
    timestamp and the one before it (-1 before the first row, which Python
    reads as the last row read); the upper index clamped past the end; the
    fraction by ``/`` on int64 arrays, which Python 2 floors and which gives 0
    for ``x / 0``; the fork's own slerp (its linear branch for ``d >= 1``, the
    sine scales, the sign flip for ``d < 0``) and quaternion-to-matrix formula.
    Poses absolute (northing, easting, altitude), as the pinned version
    reports them (docs/data.md). Returns (N, 4, 4).
    """
    requested = [int(t) for t in image_ts]
    origin = requested[0]
    last_needed = max(max(requested), origin)
    stamps, positions, quats = [], [], []
    with open(ins_csv, newline="") as fh:
        rows = csv.reader(fh)
        column = {name: i for i, name in enumerate(next(rows))}
        for row in rows:
            if row[column["ins_status"]] != GOOD:
                continue
            stamp = int(row[column["timestamp"]])
            stamps.append(stamp)
            positions.append([float(row[column[c]]) for c in ("northing", "easting", "altitude")])
            roll, pitch, yaw = (float(row[column[c]]) for c in ("roll", "pitch", "yaw"))
            x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()  # Rz(yaw) Ry(pitch) Rx(roll)
            quats.append([w, x, y, z])
            if stamp >= last_needed:
                break
    requested.insert(0, origin)  # the fork's insert into the caller's list; its pose is left out at the end
    upper = [bisect.bisect(stamps, t) for t in requested]
    lower = [u - 1 for u in upper]
    if max(upper) >= len(stamps):
        upper = [min(u, len(stamps) - 1) for u in upper]
    t, ts = np.array(requested, dtype=np.int64), np.array(stamps, dtype=np.int64)
    with np.errstate(divide="ignore"):
        fraction = np.floor_divide(t - ts[lower], ts[upper] - ts[lower])  # Python 2's int `/`: floor, x / 0 = 0
    positions, quats = np.array(positions), np.array(quats)
    out = np.zeros((len(requested), 4, 4))
    for i, (lo, up, f) in enumerate(zip(lower, upper, fraction.tolist())):
        q0, q1 = quats[lo], quats[up]
        d = float(q0 @ q1)
        if d >= 1:
            s0, s1 = 1 - f, f
        else:
            theta = np.arccos(abs(d))
            s0, s1 = np.sin((1 - f) * theta) / np.sin(theta), np.sin(f * theta) / np.sin(theta)
            if d < 0:
                s1 = -s1
        w, x, y, z = s0 * q0 + s1 * q1
        out[i, :3, :3] = [[1 - 2 * y * y - 2 * z * z, 2 * x * y - 2 * z * w, 2 * x * z + 2 * y * w],
                          [2 * x * y + 2 * z * w, 1 - 2 * x * x - 2 * z * z, 2 * y * z - 2 * x * w],
                          [2 * x * z - 2 * y * w, 2 * y * z + 2 * x * w, 1 - 2 * x * x - 2 * y * y]]
        out[i, :3, 3] = (1 - f) * positions[lo] + f * positions[up]
        out[i, 3, 3] = 1
    return out[1:]


def _good_stamps(seq_dir: Path) -> np.ndarray:
    df = pd.read_csv(seq_dir / "gps" / "ins.csv")
    return df.timestamp[df.ins_status == GOOD].to_numpy()


def _assert_release_is_the_fork(seq_dir: Path, tmp_root: Path):
    seq = read_robotcar(tmp_root, "s", sequences=[seq_dir.name], require_images=False,
                        ground_truth="release").sequences[0]
    stamps = read_timestamps(seq_dir / "stereo.timestamps")
    np.testing.assert_array_equal(seq.frame_ids, stamps)  # nothing dropped
    assert seq.dropped == 0
    expected = fork_ins_poses(seq_dir / "gps" / "ins.csv", stamps.tolist())
    np.testing.assert_allclose(seq.poses[:, :3, 3], expected[:, :3, 3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(seq.poses[:, :3, :3], expected[:, :3, :3], rtol=0, atol=1e-9)
    return seq, expected


def _secs(stamps: np.ndarray) -> np.ndarray:
    return (stamps - T0) / 1e6


def test_release_matches_the_fork_around_bad_rows_on_rows_and_past_both_ends(tmp_path):
    times = np.arange(0.0, 3.0 + 1e-9, 0.02)
    bad = (times < 0.3) | ((times > 1.4) & (times < 1.8))  # BAD rows before the first GOOD one, and a stretch
    ins = make_ins(Circle(), times, bad)
    on_rows = _secs(ins.timestamp[~bad].to_numpy()[[0, 20, -1]])  # the first GOOD row, one inside, the last
    image_s = np.sort(np.r_[-0.2, 0.1, 0.9011, 1.55, 2.3456, 3.4, on_rows])
    write_robotcar_sequence(tmp_path / "s" / "a", image_s, ins, images=False)
    seq, _ = _assert_release_is_the_fork(tmp_path / "s" / "a", tmp_path)
    # and what that is: every image has the pose of the last GOOD row at or before it, the first row before them
    good = _good_stamps(tmp_path / "s" / "a")
    rows = read_ins(tmp_path / "s" / "a" / "gps" / "ins.csv", "good")
    held = np.maximum(np.searchsorted(good, seq.frame_ids, side="right") - 1, 0)
    np.testing.assert_allclose(seq.poses[:, :3, 3], rows.positions[held], atol=1e-9)
    np.testing.assert_allclose(seq.poses[:, :3, :3], rows.rotations[held], atol=1e-12)


def test_release_wraps_to_the_last_row_read_far_before_the_log(tmp_path):
    """An image more than the span of the rows read before the first: the fraction is 3, an extrapolation along
    the line from the last row read (the first at or after the last image, not the file's last) to the first."""
    times = np.arange(0.0, 10.0 + 1e-9, 0.02)
    ins = make_ins(Circle(), times, (times > 5.0) & (times < 5.5))
    write_robotcar_sequence(tmp_path / "s" / "a", np.array([-7.0, 0.5, 1.0, 2.2, 3.0]), ins, images=False)
    seq, _ = _assert_release_is_the_fork(tmp_path / "s" / "a", tmp_path)
    rows = read_ins(tmp_path / "s" / "a" / "gps" / "ins.csv", "good")
    last_read = int(np.searchsorted(rows.timestamps, seq.frame_ids[-1]))  # the row at 3.0 s
    np.testing.assert_allclose(seq.poses[0, :3, 3], -2 * rows.positions[last_read] + 3 * rows.positions[0],
                               atol=1e-6)


def test_release_with_a_single_good_row(tmp_path):
    times = np.arange(0.0, 1.0 + 1e-9, 0.02)
    bad = np.ones(len(times), bool)
    bad[20] = False
    write_robotcar_sequence(tmp_path / "s" / "a", np.array([-0.5, 0.1, 0.4, 0.9, 2.0]),
                            make_ins(Circle(), times, bad), images=False)
    seq, _ = _assert_release_is_the_fork(tmp_path / "s" / "a", tmp_path)
    np.testing.assert_allclose(seq.poses, np.broadcast_to(seq.poses[2], seq.poses.shape), atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_release_matches_the_fork_on_random_logs(tmp_path, seed):
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.005, 0.05, 120))
    bad = rng.random(len(times)) < 0.35
    bad[rng.integers(0, 100):][:rng.integers(0, 20)] = True  # a BAD stretch
    bad[rng.integers(len(times))] = False  # at least one GOOD row
    image_s = np.unique(np.round(rng.uniform(times[0] - 1.0, times[-1] + 0.5, 40), 6))
    ins = make_ins(Circle(), times, bad)
    rows_on = rng.choice(ins.timestamp.to_numpy(), 5, replace=False)  # images exactly on rows, GOOD or not
    image_s = np.unique(np.r_[image_s, _secs(rows_on)])
    write_robotcar_sequence(tmp_path / "s" / "a", image_s, ins, images=False)
    _assert_release_is_the_fork(tmp_path / "s" / "a", tmp_path)


def test_release_refuses_a_coverage_option(robotcar):
    root, _ = robotcar
    with pytest.raises(DatasetError, match="max_gap_s 1: the release ground truth has no coverage policy"):
        read_robotcar(root, "loop", require_images=False, ground_truth="release", max_gap_s=1.0)
    with pytest.raises(DatasetError, match="max_extrapolation_s 2"):
        read_robotcar(root, "loop", require_images=False, ground_truth="release", max_extrapolation_s=2.0)
    assert len(read_robotcar(root, "loop", require_images=False, ground_truth="release", max_gap_s=MAX_GAP_S))
    with pytest.raises(DatasetError, match="sdk, sdk-good, release"):
        read_robotcar(root, "loop", require_images=False, ground_truth="all")


def test_the_config_and_the_cli_offer_the_readers_ground_truths():
    from atloc.cli.data import GROUND_TRUTH_CHOICES
    from atloc.data.readers import ground_truth_choices
    from atloc.data.sevenscenes import GROUND_TRUTHS as SEVENSCENES_GROUND_TRUTHS

    assert ground_truth_choices("robotcar") == GROUND_TRUTHS == ("sdk", "sdk-good", "release")
    assert GROUND_TRUTH_CHOICES == GROUND_TRUTHS + SEVENSCENES_GROUND_TRUTHS


# ---------------------------------------------------------------- the real LOOP files

#: ``data/RobotCar/loop/pose_stats.txt`` (mean, then population std; metres) of the MapNet release the AtLoc
#: release builds on: NVlabs/geomapnet at e9a7a8810b47304f913b05219b250680829f2946.
MAPNET_POSE_STATS = np.array([[5736292.7439845, 620252.9973381, 110.5609640], [110.9041306, 98.5296895, 1.3837798]])
#: The same file of ronferens/hyperatloc (a Python 3 fork of AtLoc) at d31ededb9ecb99dba744aaa240ff5a7a84aae282.
HYPERATLOC_POSE_STATS = np.array([[5736292.9798940, 620253.0268159, 110.5618121],
                                  [110.8581091, 98.5418615, 1.3818518]])
#: The training split's statistics under ``release``, measured here (``benchmarks/ground_truth_policies.py``).
RELEASE_POSE_STATS = np.array([[5736292.7289502, 620253.0134265, 110.5609196], [110.9067456, 98.5294802, 1.3838869]])


@pytest.fixture(scope="module")
def real_stats(real_robotcar_root) -> dict[str, np.ndarray]:
    out = {}
    for gt in GROUND_TRUTHS:
        index = read_robotcar(real_robotcar_root, "loop", "train", require_images=False, ground_truth=gt)
        assert len(index) == sum(REAL_LOOP_TRAIN.values()) and index.dropped == 0
        out[gt] = np.stack([index.positions.mean(axis=0), index.positions.std(axis=0)])  # population std
    return out


def test_real_training_statistics_against_the_published_pose_stats(real_stats):
    """Which policy the published ``pose_stats.txt`` files come from.

    - hyperatloc's file is ``sdk-good`` (GOOD rows interpolated, as the fork
      gives under Python 3's true division): equal to 1.1e-7 m, the file's 7
      decimals (asserted to 2e-7 m).
    - MapNet's file (its loader is the one the release follows, Python 2 code)
      is closest to ``release`` (GOOD rows held): 1.6 cm on the largest axis (the
      mean easting; asserted under 2 cm), 2.2 cm between the means, against
      0.24 m for either sdk policy. What is left of the 2 cm is not explained here.
    - The AtLoc release's own ``data/RobotCar/loop/pose_stats.txt`` is not in the
      reference store, so whether ``release`` reproduces it exactly could not be
      checked here.
    """
    assert np.abs(real_stats["sdk-good"] - HYPERATLOC_POSE_STATS).max() < 2e-7
    np.testing.assert_allclose(real_stats["release"], RELEASE_POSE_STATS, rtol=0, atol=1e-6)
    off = {gt: np.abs(s - MAPNET_POSE_STATS).max() for gt, s in real_stats.items()}
    assert off["release"] < 0.02 and min(off, key=off.get) == "release"
    assert np.linalg.norm(real_stats["release"][0] - MAPNET_POSE_STATS[0]) < 0.025
    assert off["sdk"] > 0.2 and off["sdk-good"] > 0.2


@pytest.mark.parametrize("name", list(REAL_LOOP_TRAIN))
def test_real_release_matches_the_fork_frame_by_frame(real_robotcar_root, name):
    seq = read_robotcar(real_robotcar_root, "loop", sequences=[name], require_images=False,
                        ground_truth="release").sequences[0]
    seq_dir = real_robotcar_root / "loop" / name
    expected = fork_ins_poses(seq_dir / "gps" / "ins.csv", read_timestamps(seq_dir / "stereo.timestamps").tolist())
    assert len(seq) == REAL_LOOP_TRAIN[name] == len(expected)
    np.testing.assert_allclose(seq.poses[:, :3, 3], expected[:, :3, 3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(seq.poses[:, :3, :3], expected[:, :3, :3], rtol=0, atol=1e-9)
    # the one image before its sequence's first GOOD row (12 ms, 08-53-56) gets that row's pose
    first_good = read_ins(seq_dir / "gps" / "ins.csv", "good")
    before = seq.frame_ids < first_good.timestamps[0]
    assert before.sum() == (1 if name == "2014-06-26-08-53-56" else 0)
    np.testing.assert_allclose(seq.poses[before, :3, 3], first_good.positions[[0] * int(before.sum())], atol=1e-9)
