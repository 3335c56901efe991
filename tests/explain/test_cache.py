"""The one forward pass per (checkpoint, sequence): contents checked against the model, reuse and invalidation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import explain.cache as cache
from atloc.errors import AtLocError, DatasetError, NoSuchSequence
from atloc.fileio import atomic_path
from atloc.models.attention import attention_statistics
from atloc.runs import open_run


def test_features_match_a_forward_pass_and_the_evaluation(atloc_run):
    run = open_run(atloc_run)
    feats = cache.sequence_features(run, "LOOP1")
    ref = feats.ref
    n = len(ref)
    assert len(feats) == n and feats.encoder.shape == (n, 2048) and feats.attended.shape == (n, 2048)
    # an independent forward pass over the dataset's own samples
    ds = run.dataset(ref.index, progress=False)
    from atloc.data.transforms import ImageNormalizer

    x = ImageNormalizer(run.stats.image)(torch.stack([ds[i]["image"] for i in range(n)]))
    with torch.no_grad():
        f = run.model.forward_features(x)
        out = run.model(x)
    # the tiny run's attention is near one-hot (2 epochs from random init), which turns the rounding of
    # another memory layout (channels-last here, contiguous in the cache) into ~0.2% changes of the outputs
    np.testing.assert_allclose(feats.encoder, f.encoder.numpy(), rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(feats.outputs, out.numpy(), rtol=1e-2, atol=1e-2)
    stats = attention_statistics(f.attention, f.encoder, f.attended)
    for k in ("row_entropy", "row_max", "branch_ratio"):
        np.testing.assert_allclose(feats.arrays[k], stats[k].numpy(), rtol=1e-2, atol=1e-3)
    assert (feats.branch_ratio > 0).all()
    # the errors are those `atloc eval` writes
    from atloc.runs.predictions import read_predictions_csv

    csv = read_predictions_csv(run.dir.predictions_csv(ref.stem)) if run.dir.predictions_csv(ref.stem).is_file() else None
    if csv is not None:
        np.testing.assert_allclose(feats.t_error_m, csv["t_error_m"], atol=1e-3)
    np.testing.assert_allclose(feats.t_true, ref.index.poses[:, :3, 3])


def test_cache_is_reused_and_recomputed_when_the_checkpoint_changes(atloc_run, monkeypatch):
    calls = []
    real = cache.compute_features
    monkeypatch.setattr(cache, "compute_features", lambda *a, **k: calls.append(1) or real(*a, **k))
    run = open_run(atloc_run, "last")
    first = cache.sequence_features(run, "LOOP1")
    again = cache.sequence_features(open_run(atloc_run, "last"), "LOOP1")
    assert len(calls) == 1
    np.testing.assert_array_equal(first.encoder, again.encoder)
    # the same file re-saved with other weights: a new digest, so computed again, and other features
    ck = torch.load(run.checkpoint_path, weights_only=True)
    ck["model_state_dict"] = {k: (v + 0.05 if v.is_floating_point() else v) for k, v in ck["model_state_dict"].items()}
    with atomic_path(run.checkpoint_path) as tmp:  # replaced, as training does: the copy's file is a hard link
        torch.save(ck, tmp)
    changed = cache.sequence_features(open_run(atloc_run, "last"), "LOOP1")
    assert len(calls) == 2
    assert not np.allclose(changed.encoder, first.encoder)
    # overwrite recomputes even when cached
    cache.sequence_features(open_run(atloc_run, "last"), "LOOP1", overwrite=True)
    assert len(calls) == 3


def test_a_damaged_or_foreign_cache_file_is_recomputed(atloc_run, monkeypatch):
    run = open_run(atloc_run)
    ref = cache.open_sequence(run, "LOOP1")
    path = cache.sequence_dir(ref) / "features.npz"
    cache.sequence_features(run, ref)
    good = path.read_bytes()
    path.write_bytes(good[:100])  # truncated
    assert len(cache.sequence_features(run, ref)) == len(ref)
    cache.write_cached(path, {"version": -1}, {"frame_ids": np.zeros(1)})  # another key
    assert len(cache.sequence_features(run, ref)) == len(ref)


def test_cache_writes_are_atomic(tmp_path, monkeypatch):
    path = tmp_path / "x.npz"
    cache.write_cached(path, {"a": 1}, {"v": np.arange(3)})

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError):
        cache.write_cached(path, {"a": 2}, {"v": np.arange(4)})
    np.testing.assert_array_equal(cache.read_cached(path, {"a": 1})["v"], np.arange(3))
    assert [p.name for p in tmp_path.iterdir()] == ["x.npz"]


def test_unknown_sequence_and_frames_name_what_exists(atloc_run):
    run = open_run(atloc_run)
    with pytest.raises(AtLocError, match=r"sequence 'NOPE' is not in .*LOOP1.*LOOP2") as err:
        cache.open_sequence(run, "NOPE")
    assert "\n" not in str(err.value)
    ref = cache.open_sequence(run, "LOOP2")
    with pytest.raises(AtLocError, match=rf"frame {len(ref)} is out of range: .* frames 0..{len(ref) - 1}"):
        cache.check_frames(ref, [0, len(ref)])
    with pytest.raises(AtLocError, match="feature 'pooled' does not exist; features: attended, encoder"):
        cache.sequence_features(run, ref).feature("pooled")


def test_only_a_missing_sequence_becomes_the_listing_other_dataset_errors_stay_as_they_are(atloc_run, monkeypatch):
    """A sequence the scene lacks is a typed error (``NoSuchSequence``), not a message that says "not found": a
    damaged file whose message happens to say so keeps its own message, naming the file."""
    run = open_run(atloc_run)
    broken = DatasetError("pose file not found", run.scene_dir / "LOOP1" / "gps" / "ins.csv")
    monkeypatch.setattr(type(run), "index", lambda self, *a, **k: (_ for _ in ()).throw(broken))
    with pytest.raises(DatasetError, match="ins.csv: pose file not found"):
        cache.open_sequence(run, "LOOP1")
    monkeypatch.setattr(type(run), "index", lambda self, *a, **k: (_ for _ in ()).throw(NoSuchSequence("gone")))
    with pytest.raises(AtLocError, match=r"sequence 'LOOP1' is not in .*LOOP2"):
        cache.open_sequence(run, "LOOP1")


def test_cli_caches_the_test_split(atloc_run, capsys):
    assert cache.COMMAND.cli(["--run", str(atloc_run), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "LOOP1" in out and "LOOP2" in out and out.count("features.npz") == 2


def test_a_run_without_checkpoint_is_one_line(atloc_run, capsys):
    for ck in (atloc_run / "checkpoints").iterdir():
        ck.unlink()
    code = cache.COMMAND.cli(["--run", str(atloc_run)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "no such checkpoint" in err


def test_is_cached_says_whether_a_forward_pass_would_be_free(atloc_run):
    run = open_run(atloc_run)
    assert not cache.is_cached(run, "LOOP2")
    feats = cache.sequence_features(run, "LOOP2")
    assert cache.is_cached(run, "LOOP2") and not cache.is_cached(run, "LOOP1")
    (cache.sequence_dir(feats.ref) / "features.npz").write_bytes(b"damaged")
    assert not cache.is_cached(run, "LOOP2")
