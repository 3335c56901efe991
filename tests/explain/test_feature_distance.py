"""Feature-distance profile (explain/feature_distance.py, paper Fig. 8).

References: distances and the training scale recomputed with numpy from the
cached features; the camera's motion from the generator's own poses
(``atloc_annotations.npz``, not the dataset reader) with scipy's Rotation.
The session runs are read through shadow copies (their files linked, an
``explain/`` of their own), so caches and outputs never land in them.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from atloc.data.index import ANNOTATIONS_FILE
from atloc.data.synth.annotations import load_annotations
from atloc.errors import AtLocError
from explain.cache import open_runs, sequence_features, split_sequences
from explain.feature_distance import (COMMAND, NORM_SUFFIX, RAW_SUFFIX, feature_distance_profile, feature_scale,
                                      main, profile_figure, strided_rows)

LABELS = ("atloc", "atloc-basic")


@pytest.fixture(scope="module")
def demo_cwd(trained_run, trained_basic_run, tmp_path_factory) -> Path:
    """A working directory holding ``runs/demo/atloc`` and ``runs/demo/atloc-basic`` (shadows of the session runs)."""
    cwd = tmp_path_factory.mktemp("fd-cwd")
    for src, name in ((trained_run, "atloc"), (trained_basic_run, "atloc-basic")):
        dst = cwd / "runs" / "demo" / name
        dst.mkdir(parents=True)
        for entry in Path(src).iterdir():
            if entry.name != "explain":
                (dst / entry.name).symlink_to(entry.absolute())
    return cwd


@pytest.fixture(scope="module")
def run_paths(demo_cwd) -> list[Path]:
    return [demo_cwd / "runs" / "demo" / name for name in LABELS]


@pytest.fixture(scope="module")
def runs(run_paths):
    return open_runs(run_paths)


def copy_data(run, dst: Path) -> Path:
    """A copy of the run's dataset root (every scene in it)."""
    shutil.copytree(run.data_root, dst, symlinks=True)
    return dst


def folder_of(run, seq: str) -> str:
    """The sequence folder an alias names."""
    return run.index("test", [seq]).sequences[0].name


def error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("python -m explain.feature_distance: error: ")
    return lines[0]


@pytest.mark.parametrize("start", [0, 5])
def test_distance_is_l2_to_the_start_frame_zero_there(runs, start):
    profile = feature_distance_profile(runs, "LOOP1", start=start, normalise="none")
    t = profile.table
    assert list(t["frame"]) == list(range(len(t))) and len(t) > start + 2
    for run, label in zip(runs, LABELS):
        feats = sequence_features(run, "LOOP1").attended.astype(np.float64)
        expected = np.sqrt(((feats - feats[start]) ** 2).sum(axis=1))
        got = t[label + RAW_SUFFIX].to_numpy()
        assert got[start] == 0.0
        assert (np.delete(got, start) > 0).all()
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)
        assert label + NORM_SUFFIX not in t  # normalise="none": raw only
    assert profile.summary().loc["atloc", "mean"] == pytest.approx(
        np.delete(t["atloc" + RAW_SUFFIX].to_numpy(), start).mean())


def test_normalised_distance_times_the_training_scale_is_raw_l2(runs):
    profile = feature_distance_profile(runs, "PROBE_STATIC", start=2, feature="encoder", normalise="train")
    for run, label in zip(runs, LABELS):
        train = np.concatenate([sequence_features(run, s).encoder for s in split_sequences(run, "train")])
        assert 2 <= len(train) <= 600  # the tiny runs: every training pair counts
        train = train.astype(np.float64)
        i, j = np.triu_indices(len(train), k=1)
        scale = np.median(np.linalg.norm(train[i] - train[j], axis=1))
        assert profile.scales[label] == pytest.approx(scale, rel=1e-6)
        feats = sequence_features(run, "PROBE_STATIC").encoder.astype(np.float64)
        raw = np.linalg.norm(feats - feats[2], axis=1)
        normed = profile.table[label + NORM_SUFFIX].to_numpy()
        np.testing.assert_allclose(normed * scale, raw, rtol=1e-6, atol=1e-9)
        assert abs(scale - 1.0) > 1e-3  # else the check above could not tell normalised from raw
    assert profile.summary()["scale"].to_dict() == profile.scales


def test_training_scale_takes_evenly_strided_frames_when_many():
    rows = strided_rows(1000, 600)
    assert len(rows) == 600 and rows[0] == 0 and rows[-1] == 999 and (np.diff(rows) > 0).all()
    assert list(strided_rows(7, 600)) == list(range(7))
    x = np.random.default_rng(0).normal(size=(40, 5))
    sub = x[strided_rows(40, 9)]
    i, j = np.triu_indices(len(sub), k=1)
    assert feature_scale(x, at_most=9) == pytest.approx(np.median(np.linalg.norm(sub[i] - sub[j], axis=1)))


def test_camera_motion_and_annotations_follow_the_generators_poses(runs):
    start = 3
    profile = feature_distance_profile(runs, "LOOP1", start=start, normalise="none")
    t = profile.table
    ann = load_annotations(runs[0].data_root / runs[0].config.data.scene / folder_of(runs[0], "LOOP1"))
    row = {int(f): k for k, f in enumerate(ann["frame_ids"])}
    rows = [row[int(f)] for f in t["frame_id"]]
    poses = ann["poses"][rows]
    np.testing.assert_allclose(t["displacement_m"], np.linalg.norm(poses[:, :3, 3] - poses[start, :3, 3], axis=1),
                               atol=1e-4)
    angles = np.degrees((Rotation.from_matrix(poses[start, :3, :3]).inv()
                         * Rotation.from_matrix(poses[:, :3, :3])).magnitude())
    np.testing.assert_allclose(t["rotation_deg"], angles, atol=1e-3)
    assert t["displacement_m"].max() > 1.0  # LOOP1 drives: a wrong start frame would show
    for k in ("distractor_fraction", "light_level", "glare_strength"):
        np.testing.assert_allclose(t[k], ann[k][rows], err_msg=k)
    assert set(profile.annotation_columns) >= {"distractor_fraction", "light_level"}
    fig = profile_figure(profile)
    assert len([a for a in fig.axes if a.get_xlabel() or a.get_ylabel()]) >= 3
    assert "LOOP1" in fig.axes[0].get_title()


def test_cli_with_only_seq_opens_the_demo_runs_and_writes_csv_and_png(demo_cwd, monkeypatch, capsys):
    monkeypatch.chdir(demo_cwd)
    assert COMMAND.cli(["--seq", "PROBE_STATIC", "--no-progress"]) == 0
    out = capsys.readouterr().out
    folder = demo_cwd / "runs" / "demo" / "atloc" / "explain" / "feature_distance"
    csvs, pngs = list(folder.glob("PROBE_STATIC*.csv")), list(folder.glob("PROBE_STATIC*.png"))
    assert len(csvs) == 1 and len(pngs) == 1
    assert pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and pngs[0].stat().st_size > 10_000
    table = pd.read_csv(csvs[0])
    for label in LABELS:
        assert label + NORM_SUFFIX in table and label + RAW_SUFFIX in table
        assert label in out
    assert {"frame", "frame_id", "displacement_m", "rotation_deg", "distractor_fraction"} <= set(table)
    assert table.loc[0, "atloc" + NORM_SUFFIX] == 0.0 and table["displacement_m"].max() < 1e-3  # a still camera
    assert str(csvs[0].name) in out and str(pngs[0].name) in out and "mean" in out


def test_no_runs_found_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert COMMAND.cli(["--seq", "LOOP1"]) == 2
    assert "runs/demo/atloc" in error_line(capsys)


@pytest.mark.parametrize("flags, listed", [
    (["--seq", "NOWHERE"], ["LOOP1", "PROBE_STATIC", "PROBE_LIGHT"]),
    (["--seq", "LOOP1", "--feature", "pooled"], ["attended", "encoder"]),
    (["--seq", "LOOP1", "--start", "999"], ["frames 0.."]),
    (["--seq", "LOOP1", "--start", "-1"], ["frames 0.."]),
])
def test_bad_input_is_one_line_listing_what_exists(run_paths, tmp_path, capsys, flags, listed):
    argv = [a for p in run_paths for a in ("--run", str(p))] + ["--out", str(tmp_path), "--no-progress", *flags]
    assert COMMAND.cli(argv) == 2
    line = error_line(capsys)
    for word in listed:
        assert word in line
    assert not list(tmp_path.iterdir())


def test_runs_seeing_different_frames_are_refused(runs, run_paths, tmp_path):
    data = copy_data(runs[0], tmp_path / "data")
    seq_dir = data / runs[0].config.data.scene / folder_of(runs[0], "LOOP1")
    stamps = (seq_dir / "stereo.timestamps").read_text().splitlines()
    (seq_dir / "stereo.timestamps").write_text("\n".join(stamps[:-3]) + "\n")
    other = open_runs([run_paths[1]], root=data)[0]
    with pytest.raises(AtLocError) as err:
        feature_distance_profile([runs[0], other], "LOOP1")
    msg = str(err.value)
    assert "\n" not in msg and "different frames" in msg
    assert f"{len(runs[0].index('test', ['LOOP1']).sequences[0])} frames" in msg and str(data) in msg


def test_a_dataset_without_annotations_gives_the_rest(run_paths, runs, tmp_path, caplog, capsys):
    data = copy_data(runs[0], tmp_path / "data")
    removed = list(data.rglob(ANNOTATIONS_FILE))
    assert removed
    for path in removed:
        path.unlink()
    caplog.set_level("INFO")
    csv_path, png_path = main("LOOP1", run_paths, start=1, root=data, out=tmp_path / "out", progress=False)
    assert png_path.is_file()
    table = pd.read_csv(csv_path)
    assert not {"distractor_fraction", "distractor_count", "light_level", "glare_strength", "daylight"} & set(table)
    assert {"frame", "frame_id", "displacement_m", "rotation_deg", "atloc" + NORM_SUFFIX} <= set(table)
    assert table.loc[1, "atloc-basic" + NORM_SUFFIX] == 0.0
    assert f"no {ANNOTATIONS_FILE}" in caplog.text
    profile = feature_distance_profile(open_runs(run_paths, root=data), "LOOP1")
    assert profile.annotation_columns == []
    assert len([a for a in profile_figure(profile).axes if a.get_ylabel()]) == 3  # two panels (one twin axis)
