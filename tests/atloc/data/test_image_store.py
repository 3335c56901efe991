"""The cached image store: content, keying (never stale), atomic builds, bad images."""

import os
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from atloc.data.image_store import ImageStore, loader_cache_name, resized_shape, store_key
from atloc.data.index import DatasetIndex, Intrinsics, Sequence
from atloc.errors import DatasetError


def load_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DatasetError("cannot decode image", path)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def make_index(root: Path, frames=(5, 4), size=(48, 64)) -> DatasetIndex:
    rng = np.random.default_rng(0)
    seqs = []
    for s, n in enumerate(frames):
        folder = root / "scene" / f"seq-{s + 1:02d}"
        folder.mkdir(parents=True)
        paths = []
        for i in range(n):
            p = folder / f"frame-{i:06d}.color.png"
            cv2.imwrite(str(p), rng.integers(0, 256, size=(*size, 3), dtype=np.uint8))
            paths.append(p)
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, 0, 3] = np.arange(n) + 10 * s
        seqs.append(Sequence(folder.name, np.arange(n), paths, poses))
    return DatasetIndex("7scenes", root, "scene", "train", seqs, Intrinsics(50, 50, 32, 24, size[1], size[0]))


def test_resized_shape():
    assert resized_shape(480, 640, 256) == (256, 341)
    assert resized_shape(960, 1280, 256) == (256, 341)
    assert resized_shape(640, 480, 256) == (341, 256)
    assert resized_shape(256, 256, 256) == (256, 256)


def test_store_holds_resized_images_in_order(tmp_path):
    index = make_index(tmp_path)
    store = ImageStore.for_index(index, 24, cache_dir=tmp_path / "cache", loader=load_rgb, progress=False)
    assert len(store) == 9 and store.image_shape == (24, 32)
    for i, p in enumerate(index.image_paths):
        expected = cv2.resize(load_rgb(p), (32, 24), interpolation=cv2.INTER_AREA)
        np.testing.assert_array_equal(store[i], expected)
    assert store.meta["frames"] == 9 and store.meta["short_side"] == 24
    assert not list((tmp_path / "cache").glob("*.tmp*"))


def test_second_open_is_a_cache_hit(tmp_path):
    index = make_index(tmp_path)
    calls = []

    def counting(p):
        calls.append(p)
        return load_rgb(p)

    a = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=counting, progress=False)
    n = len(calls)
    b = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=counting, progress=False)
    assert len(calls) == n and a.path == b.path


def test_a_store_whose_description_was_lost_gets_it_back(tmp_path):
    """A builder killed between renaming the store and writing its .json: the next open writes the .json."""
    index = make_index(tmp_path)
    first = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    meta = first.meta
    first.path.with_suffix(".json").unlink()
    again = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    assert again.meta == meta and again.meta["shape"] == [9, 24, 32, 3]


def test_a_changed_image_is_never_served_stale(tmp_path):
    index = make_index(tmp_path)
    a = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    target = index.image_paths[3]
    before = a[3].copy()
    cv2.imwrite(str(target), np.zeros((48, 64, 3), np.uint8))
    st = os.stat(target)
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # mtime granularity
    b = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    assert b.path != a.path
    assert b[3].max() == 0 and before.max() > 0
    # other sizes are other keys too
    assert ImageStore.for_index(index, 20, cache_dir=tmp_path / "c", loader=load_rgb, progress=False).image_shape \
        == (20, 27)


def test_an_image_rewritten_with_the_same_size_gets_a_new_key(tmp_path):
    """A same-sized rewrite tells by its modification and status-change times: the key must include them."""
    index = make_index(tmp_path)
    a = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    target = index.image_paths[3]
    data = target.read_bytes()
    target.write_bytes(data)  # same bytes, same size
    st = os.stat(target)
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False).path != a.path


def write_uncompressed(path: Path, rgb: np.ndarray) -> None:
    """``rgb`` into ``path`` in place (the same inode, as ``cp`` onto it does); uncompressed, so its size depends
    on the image's shape alone."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 0])
    assert ok
    with open(path, "r+b") as fh:
        fh.truncate(0)
        fh.write(buf.tobytes())


def test_an_image_rewritten_in_place_with_its_old_size_and_mtime_is_not_served_stale(tmp_path):
    """Re-processing a dataset may rewrite a file in place and set its old mtime back (``cp``, then
    ``os.utime``): its status-change time, which no call sets back, tells."""
    index = make_index(tmp_path)
    target = index.image_paths[3]
    old = load_rgb(target)
    write_uncompressed(target, old)
    a = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    st = os.stat(target)
    time.sleep(0.05)  # past the file system's coarse clock tick
    write_uncompressed(target, 255 - old)
    os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns))
    now = os.stat(target)
    assert (now.st_size, now.st_mtime_ns, now.st_ino) == (st.st_size, st.st_mtime_ns, st.st_ino)
    b = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    assert b.path != a.path and b.key != a.key
    np.testing.assert_array_equal(b[3], cv2.resize(255 - old, (32, 24), interpolation=cv2.INTER_AREA))


@pytest.mark.parametrize("part", ["st_size", "st_mtime_ns", "st_ctime_ns", "st_ino"])
def test_key_holds_each_part_of_a_files_identity(tmp_path, monkeypatch, part):
    index = make_index(tmp_path)
    paths = index.image_paths
    base = store_key(paths, 24, "x")
    real = os.stat

    def stat(path, *args, **kwargs):
        st = real(path, *args, **kwargs)
        if Path(path) != paths[2]:
            return st
        fields = {f: getattr(st, f) for f in ("st_size", "st_mtime_ns", "st_ctime_ns", "st_ino")}
        fields[part] += 1
        return SimpleNamespace(**fields)

    with monkeypatch.context() as m:
        m.setattr(os, "stat", stat)
        changed = store_key(paths, 24, "x")
    assert changed != base and store_key(paths, 24, "x") == base


def test_the_store_knows_its_key(tmp_path):
    index = make_index(tmp_path)
    store = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    assert store.key == store_key(index.image_paths, 24, loader_cache_name(load_rgb))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "wrong-count"])
def test_a_damaged_store_file_is_rebuilt(tmp_path, caplog, damage):
    index = make_index(tmp_path)
    a = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    reference = np.array(a.images)
    del a
    path = next((tmp_path / "c").glob("*.npy"))
    if damage == "truncate":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a numpy file")
    else:
        np.save(path, reference[:-1])
    with caplog.at_level("WARNING", logger="atloc.data.image_store"):
        b = ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    np.testing.assert_array_equal(np.array(b.images), reference)
    assert any("rebuilding" in r.getMessage() and str(path) in r.getMessage() for r in caplog.records)


def test_key_depends_on_paths_and_order(tmp_path):
    index = make_index(tmp_path)
    paths = index.image_paths
    assert store_key(paths, 24, "x") != store_key(paths[::-1], 24, "x")
    assert store_key(paths, 24, "x") != store_key(paths, 24, "y")
    assert store_key(paths, 24, "x") == store_key(list(paths), 24, "x")


def test_missing_and_corrupt_images_fail_at_construction(tmp_path):
    index = make_index(tmp_path)
    index.image_paths[2].write_bytes(b"\x89PNG\r\n\x1a\n broken")
    with pytest.raises(DatasetError, match="frame-000002.color.png"):
        ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
    assert not list((tmp_path / "c").glob("*"))  # nothing half-written left behind
    index.image_paths[2].unlink()
    with pytest.raises(DatasetError, match="image file missing"):
        ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)


def test_image_of_another_size_is_named(tmp_path):
    index = make_index(tmp_path)
    cv2.imwrite(str(index.image_paths[4]), np.zeros((40, 64, 3), np.uint8))
    with pytest.raises(DatasetError, match="frame-000004"):
        ImageStore.for_index(index, 24, cache_dir=tmp_path / "c", loader=load_rgb, progress=False)
