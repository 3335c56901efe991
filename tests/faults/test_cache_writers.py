"""The image store and the explain cache under SIGKILL and with two writers at once.

A writer is a real process. To land kills inside the write rather than in
the milliseconds it takes on tiny data, the writer process slows itself down
(the image loader sleeps per image; the explain cache's ``np.savez`` writes
its bytes in chunks with pauses); the code under test, ``ImageStore`` and
``explain.cache``, is unchanged. After every kill no partial file may be
visible (a store or cache file there loads and equals the reference), and
the next writer completes and removes what the killed one left.
"""

from __future__ import annotations

import hashlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from atloc.data.image_store import ImageStore, image_loader
from atloc.data.readers import open_index

pytestmark = pytest.mark.slow

#: Kills per writer in CI; ``ATLOC_FAULT_KILLS=20`` runs more by hand (README).
KILLS = int(os.environ.get("ATLOC_FAULT_KILLS", "5"))

STORE_WRITER = r"""
import hashlib, sys, time
from pathlib import Path
import numpy as np
from atloc.data.image_store import ImageStore, image_loader, loader_cache_name
from atloc.data.readers import open_index

root, cache, delay = Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3])
index = open_index("robotcar", root, "street", "train")
real = image_loader("robotcar")

def slow(path):
    time.sleep(delay)
    return real(path)

slow.cache_name = loader_cache_name(real)  # the same store key as the real loader's
print("ready", flush=True)
store = ImageStore.for_index(index, 48, cache, loader=slow, threads=1, progress=False)
print(store.path.name, hashlib.sha256(np.ascontiguousarray(store.images).tobytes()).hexdigest(), flush=True)
"""

CACHE_WRITER = r"""
import io, sys, time
from pathlib import Path
import numpy as np

real_savez = np.savez

def slow_savez(file, *args, **kwargs):
    print("writing", flush=True)
    buffer = io.BytesIO()
    real_savez(buffer, *args, **kwargs)
    data = buffer.getvalue()
    step = max(1, len(data) // 10)
    with open(file, "wb") as fh:
        for i in range(0, len(data), step):
            fh.write(data[i:i + step])
            fh.flush()
            time.sleep(float(sys.argv[2]))

np.savez = slow_savez
from atloc.runs import open_run
from explain.cache import sequence_dir, sequence_features

run = open_run(Path(sys.argv[1]))
print("ready", flush=True)
feats = sequence_features(run, "LOOP1")
print(sequence_dir(feats.ref) / "features.npz", flush=True)
"""


def _start(script: str, *args) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", script, *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    return proc


def _wait_ready(proc: subprocess.Popen) -> None:
    line = proc.stdout.readline()
    assert line.strip() == "ready", (line, proc.stderr.read() if proc.poll() is not None else "")


def _temporaries(folder: Path, pid: int | None = None) -> list[Path]:
    """atomic_path's temporaries under ``folder`` (of process ``pid`` only, when given)."""
    found = list(folder.rglob(".*.tmp*")) if folder.is_dir() else []
    return [p for p in found if pid is None or f"-{pid}.tmp" in p.name]


def _digest(images: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(images).tobytes()).hexdigest()


@pytest.fixture
def reference_store(tiny_street, tmp_path) -> tuple[str, str]:
    """(file name, content digest) of the training split's store, built in this process with the real loader."""
    index = open_index("robotcar", tiny_street, "street", "train")
    store = ImageStore.for_index(index, 48, tmp_path / "reference", loader=image_loader("robotcar"), progress=False)
    return store.path.name, _digest(store.images)


def _visible_stores_are_whole(cache: Path, reference: tuple[str, str]) -> None:
    for path in cache.glob("[!.]*.npy"):
        assert path.name == reference[0]
        assert _digest(ImageStore(path).images) == reference[1], f"{path} is visible but not the whole store"


def test_a_store_build_killed_anywhere_leaves_no_partial_store(tiny_street, tmp_path, reference_store):
    cache, rng = tmp_path / "cache", random.Random(int(os.environ.get("ATLOC_FAULT_SEED", "0")))
    frames, delay = 56, 0.02
    landed = 0
    for _ in range(KILLS):
        proc = _start(STORE_WRITER, tiny_street, cache, delay)
        _wait_ready(proc)
        time.sleep(rng.uniform(0, frames * delay))
        landed += bool(_temporaries(cache, proc.pid))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        _visible_stores_are_whole(cache, reference_store)
        (cache / reference_store[0]).unlink(missing_ok=True)  # so the next writer builds again
    print(f"image store: {KILLS} kills, {landed} inside the write")
    assert landed >= 1, "no kill landed while the store was being written; lengthen the delay"
    proc = _start(STORE_WRITER, tiny_street, cache, 0.0)
    _wait_ready(proc)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert out.split() == list(reference_store)
    _visible_stores_are_whole(cache, reference_store)
    assert _temporaries(cache) == [], "the killed writers' temporaries were not removed"
    assert (cache / reference_store[0]).with_suffix(".json").is_file()


def test_two_processes_building_the_same_store_both_end_with_it(tiny_street, tmp_path, reference_store):
    cache = tmp_path / "cache"
    procs = [_start(STORE_WRITER, tiny_street, cache, 0.01) for _ in range(2)]
    for proc in procs:
        _wait_ready(proc)
    for proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert out.split() == list(reference_store)  # each process read a whole, correct store
    _visible_stores_are_whole(cache, reference_store)
    assert _temporaries(cache) == []


@pytest.fixture
def reference_features(world) -> dict[str, np.ndarray]:
    """The LOOP1 forward pass of the world's run, computed in this process (then removed again)."""
    import shutil

    from atloc.runs import open_run
    from explain.cache import sequence_dir, sequence_features

    feats = sequence_features(open_run(world.run), "LOOP1")
    path = sequence_dir(feats.ref) / "features.npz"
    with np.load(path) as data:
        reference = {k: data[k] for k in data.files}
    shutil.rmtree(world.run / "explain")
    return reference


def _visible_cache_is_whole(run: Path, reference: dict[str, np.ndarray]) -> int:
    found = list((run / "explain").rglob("[!.]*.npz")) if (run / "explain").is_dir() else []
    for path in found:
        with np.load(path) as data:
            assert set(data.files) == set(reference), path
            for k in reference:
                np.testing.assert_array_equal(data[k], reference[k], err_msg=f"{path}: {k}")
    return len(found)


def test_explain_caching_killed_anywhere_leaves_no_partial_file(world, reference_features):
    rng = random.Random(int(os.environ.get("ATLOC_FAULT_SEED", "0")) + 1)
    landed = 0
    for k in range(KILLS):
        proc = _start(CACHE_WRITER, world.run, 0.1)
        _wait_ready(proc)
        if k % 3 == 2:  # anywhere in the forward pass (how long it takes depends on the machine)
            time.sleep(rng.uniform(0.0, 1.0))
        else:  # inside the write: ten chunks 0.1 s apart
            assert proc.stdout.readline().strip() == "writing", proc.stderr.read()
            time.sleep(rng.uniform(0.0, 1.0))
        landed += bool(_temporaries(world.run / "explain", proc.pid))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if _visible_cache_is_whole(world.run, reference_features):
            for path in (world.run / "explain").rglob("[!.]*.npz"):
                path.unlink()  # the next writer must write again
    print(f"explain cache: {KILLS} kills, {landed} inside the write")
    assert landed >= 1, "no kill landed while the cache file was being written; lengthen the pauses"
    proc = _start(CACHE_WRITER, world.run, 0.0)
    _wait_ready(proc)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert _visible_cache_is_whole(world.run, reference_features) == 1
    assert Path(out.splitlines()[-1]).is_file()
    assert _temporaries(world.run / "explain") == [], "the killed writers' temporaries were not removed"


def test_two_processes_caching_the_same_sequence_both_end_with_it(world, reference_features):
    procs = [_start(CACHE_WRITER, world.run, 0.05) for _ in range(2)]
    for proc in procs:
        _wait_ready(proc)
    outs = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        outs.append(out.splitlines()[-1])
    assert outs[0] == outs[1]
    assert _visible_cache_is_whole(world.run, reference_features) == 1
    assert _temporaries(world.run / "explain") == []
