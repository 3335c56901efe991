"""The release's image-pose pairing, against a simulation of how its RobotCar loader built its lists."""

from dataclasses import replace

import numpy as np
import pytest

from atloc.data.pairing import paired_index, processed_release_pairing, release_pairing
from atloc.data.robotcar import read_robotcar
from atloc.errors import AtLocError


def simulate_release_lists(lengths: list[int]) -> list[tuple[int, int]]:
    """(sequence, frame) of the image the release's ``RobotCar`` dataset returns with each pose.

    Built as its ``__init__`` builds them: per sequence of the split, the list of
    image timestamps goes to ``interpolate_ins_poses(..., ts[seq], ts[seq][0])``,
    whose ``interpolate_poses`` inserts the origin timestamp at the front of the
    caller's list and returns one pose per original timestamp; the image list is
    then extended from the mutated list. Item ``i`` is (images[i], poses[i]) for
    ``i < len(poses)``. Timestamps stand for themselves here: (sequence, frame).
    """
    def interpolate_poses(requested: list, origin) -> list:
        requested.insert(0, origin)  # the caller's list, mutated
        return [("pose of", t) for t in requested[1:]]

    imgs, poses = [], []
    for k, n in enumerate(lengths):
        ts = [(k, i) for i in range(n)]
        poses += interpolate_poses(ts, ts[0])
        imgs += list(ts)
    return [imgs[i] for i in range(len(poses))]


@pytest.mark.parametrize("lengths", [[1], [5], [3, 4], [4, 3, 6], [2, 1, 1, 5], [1, 1, 1, 1], [3040, 3164]])
def test_release_pairing_is_the_release_lists(lengths):
    expected = simulate_release_lists(lengths)
    got = release_pairing(lengths)
    assert got.shape == (sum(lengths), 2) and got.dtype == np.int64
    assert [tuple(p) for p in got.tolist()] == expected


def simulate_processed_images(lengths: list[int]) -> list[tuple[int, int]]:
    """(sequence, frame) of the raw image in the file the release's evaluation reads with each pose, when the
    files are those ``process_robotcar.py`` wrote from the same split.

    The script builds the same ``RobotCar`` dataset (so the same mutated timestamp lists), reads the split's
    timestamps afresh into ``im_filenames`` (unmutated, one per pose), and saves dataset item ``i``'s image
    under ``im_filenames[i]``. The evaluation's dataset then reads the file at its mutated list's entry ``i``.
    """
    raw_of_item = simulate_release_lists(lengths)  # what the processing pass's item i holds
    names = [(k, j) for k, n in enumerate(lengths) for j in range(n)]  # im_filenames, unmutated
    written = {name: raw_of_item[i] for i, name in enumerate(names)}
    return [written[name] for name in simulate_release_lists(lengths)]  # the files evaluation opens


@pytest.mark.parametrize("lengths", [[1], [2], [6], [3, 4], [4, 3, 6], [2, 1, 1, 5], [3438], [3356, 3438]])
def test_processed_release_pairing_is_what_process_robotcar_wrote(lengths):
    expected = simulate_processed_images(lengths)
    got = processed_release_pairing(lengths)
    assert got.shape == (sum(lengths), 2) and got.dtype == np.int64
    assert [tuple(p) for p in got.tolist()] == expected


def test_processed_pairing_of_one_sequence_is_two_frames_behind():
    """The release's LOOP test split, LOOP2 alone: pose j on raw image j - 2, the first two poses on image 0."""
    frames = processed_release_pairing([7])[:, 1]
    np.testing.assert_array_equal(frames, [0, 0, 0, 1, 2, 3, 4])
    np.testing.assert_array_equal(release_pairing([7])[:, 1], [0, 0, 1, 2, 3, 4, 5])  # one behind


def test_release_pairing_shifts_each_sequence_one_frame_more():
    pairs = release_pairing([6, 6, 6])
    seq, frame = pairs[:, 0], pairs[:, 1]
    for k in range(3):
        j = np.arange(6)
        own = slice(6 * k, 6 * k + 6)
        later = j >= k + 1
        np.testing.assert_array_equal(seq[own][later], k)
        np.testing.assert_array_equal(frame[own][later], j[later] - k - 1)  # k + 1 frames behind
        assert (seq[own][k], frame[own][k]) == (k, 0)  # pose k: the first image
        assert (seq[own][:k] < k).all()  # the first poses: images of the sequences before
    with pytest.raises(ValueError):
        release_pairing([3, 0])


def test_paired_index_keeps_poses_and_ids_and_moves_images(robotcar):
    root, _ = robotcar
    index = read_robotcar(root, "loop", require_images=False)
    paired = paired_index(index, "release")
    assert paired_index(index, "exact") is index
    a, b = index.sequences
    for got, own in zip(paired.sequences, index.sequences):
        np.testing.assert_array_equal(got.frame_ids, own.frame_ids)
        np.testing.assert_array_equal(got.poses, own.poses)
    assert paired.sequences[0].image_paths == [a.image_paths[0]] + a.image_paths[:-1]
    assert paired.sequences[1].image_paths == [a.image_paths[-1], b.image_paths[0]] + b.image_paths[:-2]
    twice = paired_index(index, "release-processed")
    assert twice.sequences[0].image_paths == [a.image_paths[0]] * 2 + a.image_paths[:-2]
    # b's pose 0 reads a's last file, which holds a's image n-2; poses 1 and 2 read b's first file, which holds
    # a's last image; pose 3 reads b's second file (b's first image); pose j >= 4 b's image j - 4
    assert twice.sequences[1].image_paths == [a.image_paths[-2], a.image_paths[-1], a.image_paths[-1],
                                              b.image_paths[0]] + b.image_paths[:-4]


def test_paired_index_refuses_dropped_frames_and_leaves_7scenes_alone(robotcar, sevenscenes):
    root, _ = robotcar
    index = read_robotcar(root, "loop", require_images=False)
    dropped = replace(index, sequences=[replace(index.sequences[0], dropped=2), index.sequences[1]])
    with pytest.raises(AtLocError, match=rf"{index.sequences[0].name} \(2\).*--ground-truth release"):
        paired_index(dropped, "release")
    with pytest.raises(AtLocError, match="--pairing nearest"):
        paired_index(index, "nearest")
    from atloc.data.sevenscenes import read_sevenscenes

    seven = read_sevenscenes(sevenscenes[0], "chess", require_images=False)
    assert paired_index(seven, "release") is seven
