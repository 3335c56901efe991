"""The explain cache key (explain/cache_key.py): it names all a result was computed from, so none is read stale.

Images rewritten in place (same names, sizes and modification times), other
crops, resizes, reader options, method options and annotations all give new
results without reading the old entry; each field of the key follows what it
stands for; the code version follows the source of the computing modules.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

import explain.cache as cache
import explain.cache_key as ck
import explain.saliency as sal
from atloc.data.index import ANNOTATIONS_FILE
from atloc.runs import open_run
from atloc.runs.config import DataConfig
from tests.helpers import count_calls, link_copy

SEQ = "LOOP1"


@pytest.fixture
def data(tiny_street, tmp_path) -> Path:
    """A private copy of the tiny street whose LOOP1 PNGs are stored uncompressed, so that other pixels keep
    the file's size (a rewrite in place can then restore the size and the modification time)."""
    root = Path(shutil.copytree(tiny_street, tmp_path / "street-copy"))
    for path in images_of(root):
        st = os.stat(path)
        write_png(path, cv2.imread(str(path), cv2.IMREAD_UNCHANGED))
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    return root


@pytest.fixture
def counting(monkeypatch) -> dict[str, int]:
    """How many times the forward pass and the saliency maps were computed."""
    calls = {"features": 0, "saliency": 0}
    count_calls(monkeypatch, calls, "features", cache, "compute_features")
    count_calls(monkeypatch, calls, "saliency", sal, "compute_sequence_saliency")
    return calls


@pytest.fixture
def fresh_code_version():
    """Tests that change what ``code_version`` reads: its per-process memo is cleared before and after."""
    ck.code_version.cache_clear()
    yield
    ck.code_version.cache_clear()


def sequence_folder(root: Path, seq: str = SEQ) -> Path:
    aliases = json.loads((root / "street" / "atloc_dataset.json").read_text())["aliases"]
    return root / "street" / aliases[seq]


def images_of(root: Path, seq: str = SEQ) -> list[Path]:
    return sorted((sequence_folder(root, seq) / "stereo" / "centre").glob("*.png"))


def write_png(path: Path, raw: np.ndarray) -> None:
    """Rewrite ``path`` in place (the same inode, as ``cp`` onto it does), uncompressed."""
    ok, buf = cv2.imencode(".png", raw, [cv2.IMWRITE_PNG_COMPRESSION, 0])
    assert ok
    with open(path, "r+b" if path.exists() else "wb") as fh:
        fh.truncate(0)
        fh.write(buf.tobytes())


def rewrite_in_place(root: Path) -> None:
    """Other pixels in every LOOP1 image, with the old names, sizes and modification times."""
    for path in images_of(root):
        st = os.stat(path)
        write_png(path, np.ascontiguousarray(255 - cv2.imread(str(path), cv2.IMREAD_UNCHANGED)[:, ::-1]))
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
        after = os.stat(path)
        assert (after.st_size, after.st_mtime_ns, after.st_ino) == (st.st_size, st.st_mtime_ns, st.st_ino)


def edit_config(run_dir: Path, **data_fields) -> None:
    path = run_dir / "config.json"
    cfg = json.loads(path.read_text())
    cfg["data"].update(data_fields)
    path.write_text(json.dumps(cfg))


def test_images_rewritten_in_place_are_computed_again(atloc_run, trained_run, data, tmp_path, counting):
    run = open_run(atloc_run, root=data)
    old = cache.sequence_features(run, SEQ)
    old_maps = sal.sequence_saliency(old.ref, "gradxinput", "t_norm")
    assert counting == {"features": 1, "saliency": 1}
    rewrite_in_place(data)

    run = open_run(atloc_run, root=data)
    new = cache.sequence_features(run, SEQ)
    new_maps = sal.sequence_saliency(new.ref, "gradxinput", "t_norm")
    assert counting == {"features": 2, "saliency": 2}  # the old entries were not read
    cache.sequence_features(open_run(atloc_run, root=data), SEQ)  # the new ones are reused in turn
    assert counting["features"] == 2
    # what a fresh run copy computes on a fresh copy of the rewritten data
    fresh_run = open_run(link_copy(trained_run, tmp_path / "fresh-run"),
                         root=shutil.copytree(data, tmp_path / "fresh-data"))
    fresh = cache.sequence_features(fresh_run, SEQ)
    fresh_maps = sal.sequence_saliency(fresh.ref, "gradxinput", "t_norm")
    for name in ("encoder", "attended", "outputs", "t_error_m"):
        np.testing.assert_allclose(new.arrays[name], fresh.arrays[name], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(new_maps, fresh_maps, atol=1e-3)
    assert not np.allclose(new.encoder, old.encoder, atol=1e-3)
    assert not np.allclose(new_maps, old_maps, atol=1e-2)


def mark_ins_rows_bad(root: Path) -> None:
    """Half of LOOP1's INS rows not INS_SOLUTION_GOOD (positions kept): ``sdk-good`` then gives other poses."""
    path = sequence_folder(root) / "gps" / "ins.csv"
    lines = path.read_text().splitlines()
    for i in range(10, len(lines) - 10, 2):
        fields = lines[i].split(",")
        fields[1] = "INS_BAD_GPS_AGREEMENT"
        lines[i] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")


def rewrite_annotations(root: Path) -> None:
    path = sequence_folder(root) / ANNOTATIONS_FILE
    with np.load(path) as held:
        arrays = {k: held[k] for k in held.files}
    arrays["light_level"] = arrays["light_level"] * 0.5
    np.savez_compressed(path, **arrays)


@pytest.mark.parametrize("change", ["crop", "resize", "ground_truth", "annotations"])
def test_a_changed_option_or_annotation_computes_the_forward_pass_again(atloc_run, data, counting, change):
    mark_ins_rows_bad(data)  # changes nothing under the run's ground truth "sdk" (every row)
    old = cache.sequence_features(open_run(atloc_run, root=data), SEQ)
    assert counting["features"] == 1
    if change == "crop":
        edit_config(atloc_run, crop_size=40)
    elif change == "resize":
        edit_config(atloc_run, resize=40)
    elif change == "ground_truth":
        edit_config(atloc_run, ground_truth="sdk-good")
    else:
        rewrite_annotations(data)
    new = cache.sequence_features(open_run(atloc_run, root=data), SEQ)
    assert counting["features"] == 2  # the old entry was not read
    if change == "ground_truth":
        assert np.abs(new.t_true - old.t_true).max() > 1e-4
    elif change in ("crop", "resize"):
        assert not np.allclose(new.encoder, old.encoder, atol=1e-4)
    cache.sequence_features(open_run(atloc_run, root=data), SEQ)
    assert counting["features"] == 2


def test_a_changed_method_option_computes_the_maps_again(atloc_run, counting):
    ref = cache.open_sequence(open_run(atloc_run), SEQ)
    few = sal.MethodOptions(ig_steps=2)
    coarse = sal.sequence_saliency(ref, "integrated_gradients", "t_norm", frames=[0, 1], options=few)
    assert sal.sequence_saliency(ref, "integrated_gradients", "t_norm", frames=[0, 1], options=few) is not None
    assert counting["saliency"] == 1
    fine = sal.sequence_saliency(ref, "integrated_gradients", "t_norm", frames=[0, 1],
                                 options=dataclasses.replace(few, ig_steps=16))
    assert counting["saliency"] == 2
    assert not np.allclose(coarse, fine, atol=1e-3)


@pytest.mark.parametrize("method", sal.METHODS)
def test_the_readers_key_is_the_writers(atloc_run, method):
    """views.trajectory reads the maps and the features under the keys explain wrote them with."""
    ref = cache.open_sequence(open_run(atloc_run), SEQ)
    target = sal.RELEASE_TARGET if method == "release" else "x"  # the release's map has a target of its own
    sal.sequence_saliency(ref, method, target, frames=[0])
    cache.sequence_features(open_run(atloc_run), SEQ)
    reader = cache.open_sequence(open_run(atloc_run), SEQ)  # another process's view of it
    assert cache.read_cached(cache.sequence_dir(reader) / f"saliency_{method}_{target}.npz",
                             sal.saliency_key(reader, method, target), arrays=False) == {}
    assert cache.read_cached(cache.sequence_dir(reader) / "features.npz", cache.features_key(reader),
                             arrays=False) == {}
    assert cache.features_key(reader) == ck.cache_key(reader, kind="features")


# ---------------------------------------------------------------- each field of the key


def subsequence(ref: cache.SequenceRef, rows: slice) -> cache.SequenceRef:
    seq = ref.index.sequences[0]
    part = dataclasses.replace(seq, frame_ids=seq.frame_ids[rows], image_paths=seq.image_paths[rows],
                               poses=seq.poses[rows])
    return dataclasses.replace(ref, index=dataclasses.replace(ref.index, sequences=[part]))


def moved_poses(ref: cache.SequenceRef) -> cache.SequenceRef:
    seq = ref.index.sequences[0]
    poses = seq.poses.copy()
    poses[0, 0, 3] += 0.01
    part = dataclasses.replace(seq, poses=poses)
    return dataclasses.replace(ref, index=dataclasses.replace(ref.index, sequences=[part]))


def with_data(ref: cache.SequenceRef, **fields) -> cache.SequenceRef:
    run = dataclasses.replace(ref.run, config=dataclasses.replace(
        ref.run.config, data=dataclasses.replace(ref.run.config.data, **fields)))
    return dataclasses.replace(ref, run=run)


def camera_models(tmp_path: Path) -> Path:
    folder = tmp_path / "models"
    folder.mkdir()
    (folder / "stereo_narrow_left_distortion_lut.bin").write_bytes(np.zeros(2).tobytes())
    return folder


def other_version(ref, root, tmp, mp):
    mp.setattr(ck, "CACHE_VERSION", ck.CACHE_VERSION + 1)
    return ref


def other_code(ref, root, tmp, mp):
    mp.setitem(ck.COMPUTED_BY, "features", ck.FORWARD_PASS + ("explain.route",))
    ck.code_version.cache_clear()
    return ref


def other_images(ref, root, tmp, mp):
    rewrite_in_place(root)
    return ref


def other_annotations(ref, root, tmp, mp):
    rewrite_annotations(root)
    return ref


def other_reader(ref, root, tmp, mp):
    mp.setattr("atloc.runs.data.reader_options", lambda data, kind: {"ground_truth": "vo"})  # a future option
    return ref


def other_stats(ref, root, tmp, mp):
    stats = ref.run.stats
    pose = dataclasses.replace(stats.pose, t_mean=np.asarray(stats.pose.t_mean) + 0.5)
    return dataclasses.replace(ref, run=dataclasses.replace(ref.run, stats=dataclasses.replace(stats, pose=pose)))


def other_precision(ref, root, tmp, mp):
    mp.setattr(ck, "PRECISION", "bf16")
    return ref


#: field -> how to change what it stands for: (ref, data root, tmp_path, monkeypatch) -> the ref to key.
FIELD_CHANGES = {
    "version": other_version,
    "code": other_code,
    "kind": None,  # the kind of result: test_kind_and_options_are_in_the_key
    "digest": lambda ref, root, tmp, mp: dataclasses.replace(ref, run=dataclasses.replace(ref.run, _digest="0" * 16)),
    "stats": other_stats,
    "sequence": lambda ref, root, tmp, mp: dataclasses.replace(ref, name="elsewhere"),
    "frames": lambda ref, root, tmp, mp: subsequence(ref, slice(0, -1)),
    "first_frame": lambda ref, root, tmp, mp: subsequence(ref, slice(1, None)),
    "images": other_images,
    "poses": lambda ref, root, tmp, mp: moved_poses(ref),
    "annotations": other_annotations,
    "data": lambda ref, root, tmp, mp: with_data(ref, crop_size=40),
    "reader": other_reader,
    "precision": other_precision,
}


def test_every_field_of_the_key_is_tested():
    assert set(FIELD_CHANGES) == set(ck.result_key("features")) | {
        "digest", "stats", "sequence", "frames", "first_frame", "images", "poses", "annotations", "data", "reader",
        "precision"}


@pytest.mark.parametrize("field", [f for f, change in FIELD_CHANGES.items() if change is not None])
def test_each_field_of_the_key_follows_what_it_stands_for(atloc_run, data, tmp_path, monkeypatch,
                                                          fresh_code_version, field):
    ref = cache.open_sequence(open_run(atloc_run, root=data), SEQ)
    base = ck.cache_key(ref, kind="features")
    assert set(base) == set(FIELD_CHANGES)
    changed = ck.cache_key(FIELD_CHANGES[field](ref, data, tmp_path, monkeypatch), kind="features")
    assert changed[field] != base[field]
    assert changed != base


def test_kind_and_options_are_in_the_key(atloc_run):
    ref = cache.open_sequence(open_run(atloc_run), SEQ)
    keys = [ck.cache_key(ref, kind="features"), ck.cache_key(ref, kind="attention", rows=[0]),
            ck.cache_key(ref, kind="attention", rows=[1]), sal.saliency_key(ref, "gradxinput", "x"),
            sal.saliency_key(ref, "gradxinput", "y"), sal.saliency_key(ref, "saliency", "x"),
            sal.saliency_key(ref, "smoothgrad", "x"),
            sal.saliency_key(ref, "smoothgrad", "x", sal.MethodOptions(smoothgrad_samples=3))]
    assert all(a != b for i, a in enumerate(keys) for b in keys[i + 1:])
    assert keys[0]["code"] != keys[3]["code"]  # the saliency module computes maps, not features


def test_annotations_key_is_none_without_the_file_and_follows_its_content(atloc_run, data):
    ref = cache.open_sequence(open_run(atloc_run, root=data), SEQ)
    digest = ck.annotations_digest(ref)
    assert digest is not None and ck.annotations_digest(ref) == digest
    # rewritten in place with other bytes of the same size and the same mtime: only its ctime and bytes tell
    path = sequence_folder(data) / ANNOTATIONS_FILE
    st = os.stat(path)
    body = bytearray(path.read_bytes())
    body[-1] ^= 0xFF
    with open(path, "r+b") as fh:
        fh.write(bytes(body))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    after = os.stat(path)
    assert (after.st_size, after.st_mtime_ns, after.st_ino) == (st.st_size, st.st_mtime_ns, st.st_ino)
    from atloc.fileio import file_digest
    assert ck.annotations_digest(ref) == file_digest(path) != digest
    (sequence_folder(data) / ANNOTATIONS_FILE).unlink()
    assert ck.annotations_digest(ref) is None


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(DataConfig) if f.name not in ck.DATA_NOT_IN_KEY])
def test_each_data_field_in_the_key_changes_it(atloc_run, tmp_path, name):
    ref = cache.open_sequence(open_run(atloc_run), SEQ)
    other = {"dataset": "7scenes", "root": tmp_path, "scene": "elsewhere", "ground_truth": "sdk-good",
             "pseudo_gt": tmp_path, "camera_models": camera_models(tmp_path), "resize": 40, "crop_size": 40,
             "preprocess": "release"}
    assert set(other) == set(ck.data_options(ref.run.config.data))  # a new field needs a value here
    base = ck.cache_key(ref, kind="features")
    changed = ck.cache_key(with_data(ref, **{name: other[name]}), kind="features")
    assert changed["data"][name] != base["data"][name]
    if name in ("camera_models", "preprocess"):  # the undistortion table and the resize are the images' identity
        assert changed["images"] != base["images"]
    if name == "dataset":  # another reader, with its own options
        assert changed["reader"] == {"focal": 525.0, "ground_truth": "dataset", "pseudo_gt": None}


def test_only_fields_that_cannot_change_the_frames_are_left_out():
    assert set(ck.DATA_NOT_IN_KEY) <= {f.name for f in dataclasses.fields(DataConfig)}
    assert set(ck.DATA_NOT_IN_KEY).isdisjoint({"dataset", "root", "scene", "ground_truth", "camera_models", "resize",
                                                "crop_size", "preprocess"})


def test_reader_part_holds_the_coverage_policy_and_ground_truth(atloc_run):
    ref = cache.open_sequence(open_run(atloc_run), SEQ)
    assert ck.cache_key(ref)["reader"] == {"max_gap_s": 5.0, "max_extrapolation_s": 1.0, "ground_truth": "sdk"}


def test_an_opened_sequence_keys_the_images_it_reads(atloc_run, data):
    """A ref whose images are opened keys what it reads; a fresh ref sees the rewritten files."""
    ref = cache.open_sequence(open_run(atloc_run, root=data), SEQ)
    before = ck.cache_key(ref)["images"]
    assert ref.dataset.store.key == before
    rewrite_in_place(data)
    assert ck.cache_key(ref)["images"] == before
    assert ck.cache_key(cache.open_sequence(open_run(atloc_run, root=data), SEQ))["images"] != before


# ---------------------------------------------------------------- the code version


def test_code_version_covers_the_modules_that_compute(fresh_code_version):
    features = dict(ck.source_files("features"))
    for name in ("explain.cache", "explain.cache_key", "atloc.models.atloc", "atloc.models.attention",
                 "atloc.models.backbone", "atloc.data.transforms", "atloc.data.datasets", "atloc.data.image_store",
                 "atloc.data.robotcar", "atloc.data.bayer", "atloc.data.undistort", "atloc.pose_metrics"):
        assert name in features and features[name].is_file(), name
    assert not any(name.startswith("atloc.data.synth") for name in features)
    assert "explain.saliency" in dict(ck.source_files("saliency")) and "explain.saliency" not in features
    assert "explain.embedding_maps" in dict(ck.source_files("embedding"))
    assert "explain.knn" in dict(ck.source_files("embedding-metrics"))
    # each kind: the forward pass and exactly the modules that compute it
    forward = set(dict(ck.source_files(None)))
    assert set(dict(ck.source_files("attention"))) - forward == {"explain.attention"}
    assert set(dict(ck.source_files("embedding"))) - forward == {"explain.split_features", "explain.embedding_maps",
                                                                  "explain.embedding_metrics"}
    assert set(dict(ck.source_files("embedding-metrics"))) - forward == {
        "explain.split_features", "explain.embedding_maps", "explain.embedding_metrics", "explain.knn"}
    methods = set(ck.SALIENCY_METHOD_MODULES)
    assert set(dict(ck.source_files("saliency"))) - forward == {"explain.saliency"} | methods
    assert set(dict(ck.source_files("sanity"))) - forward == {"explain.randomise", "explain.controls"} | methods
    with pytest.raises(Exception, match="add the modules that compute it"):
        ck.source_files("no-such-kind")


def test_code_version_changes_when_a_computing_module_changes(atloc_run, tmp_path, monkeypatch,
                                                              fresh_code_version, counting):
    scratch = []
    for name, path in ck.source_files("features"):
        copy = tmp_path / "src" / f"{name}.py"
        copy.parent.mkdir(exist_ok=True)
        shutil.copyfile(path, copy)
        scratch.append((name, copy))
    real = ck.code_version("features")
    monkeypatch.setattr(ck, "source_files", lambda kind: scratch)
    ck.code_version.cache_clear()
    run = open_run(atloc_run)
    before = ck.code_version("features")
    assert before == real  # names and bytes, not where the checkout lies
    cache.sequence_features(run, SEQ)
    edited = dict(scratch)["atloc.data.transforms"]
    edited.write_text(edited.read_text() + "\n# a changed test-time image path\n")
    assert ck.code_version("features") == before  # read once per process
    ck.code_version.cache_clear()
    after = ck.code_version("features")
    assert after != before
    assert ck.cache_key(cache.open_sequence(run, SEQ), kind="features")["code"] == after
    cache.sequence_features(run, SEQ)
    assert counting["features"] == 2  # computed again by the changed code


# ---------------------------------------------------------------- the checkpoint the results came from


def scaled_checkpoint(path: Path, factor: float, in_place: bool) -> None:
    """Write ``path`` again with every floating weight times ``factor``: in place (the same inode, as torch.save
    onto it does) or through a rename (as training does)."""
    import torch

    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    ckpt["model_state_dict"] = {k: v * factor if v.is_floating_point() else v
                                for k, v in ckpt["model_state_dict"].items()}
    if in_place:
        torch.save(ckpt, path)
    else:
        torch.save(ckpt, path.with_suffix(".new"))
        os.replace(path.with_suffix(".new"), path)


@pytest.mark.parametrize("in_place", [True, False])
def test_results_are_filed_under_the_checkpoint_bytes_they_came_from(atloc_run, counting, in_place):
    """Open a run, replace its checkpoint, compute: the results belong to the bytes loaded, and a run opened
    on the new checkpoint computes its own (a cached result served for another checkpoint was the defect)."""
    from atloc.fileio import file_digest

    old = open_run(atloc_run, "last")
    loaded = file_digest(old.checkpoint_path)
    scaled_checkpoint(old.checkpoint_path, 1.01, in_place)
    assert old.digest == loaded != file_digest(old.checkpoint_path)
    first = cache.sequence_features(old, SEQ)  # the old model's forward pass, filed under the old bytes
    new = open_run(atloc_run, "last")
    assert new.digest == file_digest(new.checkpoint_path) != old.digest
    served = cache.sequence_features(new, SEQ)
    assert counting["features"] == 2  # not read from the old model's file
    own = cache.compute_features(cache.open_sequence(new, SEQ))
    np.testing.assert_array_equal(served.outputs, own["outputs"])
    assert not np.allclose(served.outputs, first.outputs)
    # and the old model, opened again on its own bytes, reads its own results
    scaled_checkpoint(new.checkpoint_path, 1 / 1.01, in_place=False)
    again = open_run(atloc_run, "last")
    if again.digest == old.digest:  # the weights round-tripped to the very bytes
        cache.sequence_features(again, SEQ)
        assert counting["features"] == 2


def test_a_checkpoint_rewritten_while_it_is_opened_is_read_again(atloc_run, monkeypatch):
    import atloc.runs.open as opening
    from atloc.fileio import file_digest

    real = opening.load_weights
    calls = []

    def rewritten_once(path, cfg, load_model=True):
        out = real(path, cfg, load_model)
        calls.append(1)
        if len(calls) == 1:  # training writes the next epoch's checkpoint just after the load
            scaled_checkpoint(path, 2.0, in_place=True)
        return out

    monkeypatch.setattr(opening, "load_weights", rewritten_once)
    run = open_run(atloc_run, "last")
    assert len(calls) == 2 and run.digest == file_digest(run.checkpoint_path)
    fresh = real(run.checkpoint_path, run.config)[0]
    assert all(np.array_equal(a.numpy(), b.numpy()) for a, b in zip(run.model.state_dict().values(),
                                                                      fresh.state_dict().values()))
    monkeypatch.setattr(opening, "load_weights", lambda path, cfg, load_model=True: (
        scaled_checkpoint(path, 1.0, in_place=True), real(path, cfg, load_model))[1])
    with pytest.raises(Exception, match="rewritten while it was being read, 3 times"):
        open_run(atloc_run, "last")


def test_a_file_written_while_it_is_hashed_has_no_digest(tmp_path, monkeypatch):
    import atloc.fileio as fio

    path = tmp_path / "weights.pt"
    path.write_bytes(b"a" * 1000)
    real = fio.file_digest

    def hashed_while_written(where, length=16):
        out = real(where, length)
        Path(where).write_bytes(b"b" * 1000)
        return out

    monkeypatch.setattr(fio, "file_digest", hashed_while_written)
    with pytest.raises(fio.FileChanged, match="weights.pt: written while it was being read"):
        fio.content_digest(path)
    monkeypatch.setattr(fio, "file_digest", real)
    assert fio.content_digest(path) == real(path)
    os.utime(path, ns=(0, 0))  # a new version (its times), hashed again: the same bytes, the same digest
    assert fio.content_digest(path) == real(path)


def test_the_code_version_follows_the_libraries_versions(fresh_code_version, monkeypatch):
    before = ck.code_version("saliency")
    versions = ck.library_versions()
    assert set(versions) == set(ck.LIBRARIES) | {"opencv"}
    assert versions["torch"].split("+")[0] == __import__("torch").__version__.split("+")[0]
    assert versions["opencv"] == cv2.__version__
    monkeypatch.setattr(ck, "library_versions", lambda: {**versions, "captum": "0.0.1"})
    ck.code_version.cache_clear()
    assert ck.code_version("saliency") != before
