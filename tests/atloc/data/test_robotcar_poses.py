"""``atloc.data.robotcar_poses``: a sequence's poses computed once, then read from the cache until a file, the
policy or the code that computes them changes."""

import hashlib
import logging
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atloc.data import rigid, robotcar_ins, robotcar_poses, robotcar_release_poses
from atloc.data.robotcar import read_robotcar
from atloc.errors import DatasetError

from tests.atloc.data.test_robotcar import SEQ_A, _ins_path
from tests.helpers import Circle, make_ins, write_robotcar_sequence


@pytest.fixture
def counted_computes(tmp_path, monkeypatch):
    """The calls of the uncached computation (their policy arguments), with a cache folder of this test's own."""
    monkeypatch.setenv("ATLOC_CACHE_DIR", str(tmp_path / "cache"))
    calls = []
    compute = robotcar_poses.compute_sequence_poses
    monkeypatch.setattr(robotcar_poses, "compute_sequence_poses",
                        lambda *a, **k: calls.append(a[1:]) or compute(*a, **k))
    return calls


def test_a_sequences_poses_are_computed_once_then_read_until_a_file_or_the_policy_changes(robotcar, tmp_path,
                                                                                          counted_computes):
    """The second read comes from ``<cache>/poses`` with the same frames and poses; another ground truth or
    tolerance, or a rewritten ins.csv, computes afresh; a damaged entry is recomputed and replaced."""
    root, _ = robotcar
    read = lambda **k: read_robotcar(root, "loop", sequences=[SEQ_A], require_images=False, **k).sequences[0]  # noqa: E731
    first = read()
    assert counted_computes == [("sdk", 5.0, 1.0)]
    again = read()
    assert len(counted_computes) == 1
    np.testing.assert_array_equal(again.frame_ids, first.frame_ids)
    np.testing.assert_array_equal(again.poses, first.poses)
    assert again.dropped == first.dropped and again.image_paths == first.image_paths
    read(ground_truth="sdk-good"), read(max_extrapolation_s=2.0)
    assert counted_computes[1:] == [("sdk-good", 5.0, 1.0), ("sdk", 5.0, 2.0)]
    ins = pd.read_csv(_ins_path(root))
    ins["northing"] += 1.0
    ins.to_csv(_ins_path(root), index=False)
    moved = read()
    assert len(counted_computes) == 4
    np.testing.assert_allclose(moved.poses[:, 0, 3] - first.poses[:, 0, 3], 1.0, atol=1e-3)
    entries = sorted((tmp_path / "cache" / "poses").glob(f"{SEQ_A}-*.npz"))
    assert len(entries) == 4
    for entry in entries:
        entry.write_bytes(b"not an npz")
    np.testing.assert_array_equal(read().poses, moved.poses)
    assert len(counted_computes) == 5


def test_a_cached_sequence_still_warns_of_its_dropped_frames_and_bad_files_still_fail(tmp_path, counted_computes,
                                                                                       caplog):
    ins = make_ins(Circle(), np.arange(1.0, 3.0 + 1e-9, 0.02))
    write_robotcar_sequence(tmp_path / "s" / "a", np.array([-0.5, 1.5, 2.5, 4.2]), ins, images=False)
    for _ in range(2):
        with caplog.at_level(logging.WARNING, logger="atloc.data.robotcar"):
            caplog.clear()
            seq = read_robotcar(tmp_path, "s", sequences=["a"], require_images=False).sequences[0]
        assert seq.dropped == 2 and len(seq) == 2
        assert [r.getMessage().split(" (")[0] for r in caplog.records] == ["a: 2 of 4 frames dropped"]
    assert len(counted_computes) == 1
    (tmp_path / "s" / "a" / "gps" / "ins.csv").write_text("not,an,ins,log\n")
    for _ in range(2):  # an error is not cached
        with pytest.raises(DatasetError, match="ins.csv"):
            read_robotcar(tmp_path, "s", sequences=["a"], require_images=False)
    assert len(counted_computes) == 3


def test_the_key_holds_the_source_of_every_module_that_computes_the_poses(tmp_path):
    """The policies, the INS log's reading and interpolation, the release's poses and the rotation convention:
    an edit to any of them (the interpolation, say) keys every sequence afresh."""
    modules = (robotcar_poses, robotcar_ins, robotcar_release_poses, rigid)
    assert robotcar_poses.POSES_SOURCES == tuple(Path(m.__file__) for m in modules)
    whole = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in modules)).hexdigest()[:16]
    assert robotcar_poses._SOURCE_DIGEST == robotcar_poses.source_digest(robotcar_poses.POSES_SOURCES) == whole
    copies = []
    for m in modules:
        copies.append(tmp_path / Path(m.__file__).name)
        copies[-1].write_bytes(Path(m.__file__).read_bytes())
    assert robotcar_poses.source_digest(tuple(copies)) == whole
    for copy in copies:
        text = copy.read_bytes()
        copy.write_bytes(text + b"\n# an edit\n")
        assert robotcar_poses.source_digest(tuple(copies)) != whole, copy.name
        copy.write_bytes(text)


def test_an_edit_to_the_interpolation_reads_no_older_entry(robotcar, tmp_path, counted_computes, monkeypatch):
    root, _ = robotcar
    read = lambda: read_robotcar(root, "loop", sequences=[SEQ_A], require_images=False).sequences[0]  # noqa: E731
    first = read()
    assert len(counted_computes) == 1
    edited = tmp_path / "robotcar_ins.py"
    edited.write_bytes(Path(robotcar_ins.__file__).read_bytes() + b"\n# an edit\n")
    sources = tuple(edited if p == Path(robotcar_ins.__file__) else p for p in robotcar_poses.POSES_SOURCES)
    monkeypatch.setattr(robotcar_poses, "_SOURCE_DIGEST", robotcar_poses.source_digest(sources))
    np.testing.assert_array_equal(read().poses, first.poses)
    assert len(counted_computes) == 2
