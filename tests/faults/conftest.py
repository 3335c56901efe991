"""A private world per fault test: the tiny street's files and an evaluated run that reads them.

``world`` copies the dataset (under 1 MB) and the session run (``link_copy``:
checkpoints hard-linked), points the copy's config at the copied data and a
cache folder of its own, so a test may damage any file. ``snapshot`` records
what is on disk before a command so a test can check that nothing written
before was lost or changed.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import link_copy


@dataclass
class World:
    root: Path
    data: Path  # the dataset root (scene folder ``street`` below it)
    run: Path  # an ``atloc`` run, evaluated on LOOP1
    cache: Path  # the run's image stores

    @property
    def scene(self) -> Path:
        return self.data / "street"

    def seq(self, alias: str = "LOOP1") -> Path:
        """A sequence folder by alias."""
        meta = json.loads((self.scene / "atloc_dataset.json").read_text())
        return self.scene / meta["aliases"][alias]

    def images(self, alias: str = "LOOP1") -> list[Path]:
        return sorted((self.seq(alias) / "stereo" / "centre").glob("*.png"))

    def edit_config(self, **changes) -> None:
        """Set top-level (``model=...``) or nested (``data__crop_size=...``) fields of the run's config.json."""
        path = self.run / "config.json"
        config = json.loads(path.read_text())
        for key, value in changes.items():
            *parents, leaf = key.split("__")
            target = config
            for p in parents:
                target = target[p]
            target[leaf] = value
        path.write_text(json.dumps(config, indent=2))


@pytest.fixture(scope="session")
def evaluated_run(trained_run, tmp_path_factory) -> Path:
    """The session ``atloc`` run, evaluated on LOOP1 (metrics.json, predictions/). Read only: copy it."""
    from atloc.evaluate import evaluate_run

    run = link_copy(trained_run, tmp_path_factory.mktemp("faults") / "atloc")
    evaluate_run(run, sequences=["LOOP1"], workers=0, progress=False)
    return run


@pytest.fixture
def world(tiny_street, evaluated_run, tmp_path) -> World:
    w = World(root=tmp_path, data=tmp_path / "data", run=tmp_path / "run", cache=tmp_path / "cache")
    shutil.copytree(tiny_street, w.data)
    link_copy(evaluated_run, w.run)
    w.edit_config(data__root=str(w.data), data__cache_dir=str(w.cache), out=str(w.run))
    return w


def _fingerprint(path: Path) -> tuple:
    if path.suffix == ".pt":  # hundreds of MB, and only ever replaced by rename: a new inode
        st = path.stat()
        return st.st_size, st.st_mtime_ns, st.st_ino
    return (hashlib.sha256(path.read_bytes()).hexdigest(),)


def snapshot(root: Path) -> dict[str, tuple]:
    """Relative path -> fingerprint (content hash; size, mtime and inode for checkpoints) of every file."""
    return {p.relative_to(root).as_posix(): _fingerprint(p) for p in sorted(root.rglob("*")) if p.is_file()}


def changes(before: dict[str, tuple], root: Path, allowed_new: tuple[str, ...] = ()) -> list[str]:
    """What differs from ``before``: files lost or changed, and new files not under ``allowed_new`` prefixes."""
    after = snapshot(root)
    out = [f"lost {k}" for k in before if k not in after]
    out += [f"changed {k}" for k in before if k in after and after[k] != before[k]]
    out += [f"new {k}" for k in after if k not in before and not k.startswith(allowed_new)]
    return out
